"""Human-preference losses for fine-tuning the SI model (paper Eq 2, Eq 3, CE ablation).

All three take `dist`, the SI model's (B, K) softmax output over the candidate
set Φ, and index tensors naming which candidates a person was shown.

Eq 2 and Eq 3 are weighted cross entropies whose weights w_i = sg(D(φ_i)) + p·y_i
carry a stop-gradient, so they are *not* non-negative: a rejected candidate has
w_i = D(φ_i) - p/(N-1), which is negative when D(φ_i) is small. With log clamped
at 1e-8 the loss is bounded below by -p·ln(1e8) ≈ -4.6 at p = 0.25.
"""

from __future__ import annotations

import math

import torch

LOG_FLOOR = 1e-8
"""Probabilities are clamped here before the log so a collapsed candidate cannot give inf."""

_ROW_SUM_TOL = 1e-4


def _check_dist(dist: torch.Tensor) -> None:
    if dist.dim() != 2 or dist.shape[1] < 2:
        raise ValueError(f"dist must be (B, K) with K >= 2, got shape {tuple(dist.shape)}")
    if not torch.is_floating_point(dist):
        raise ValueError(f"dist must be floating point, got {dist.dtype}")
    if not bool(torch.isfinite(dist).all()) or bool((dist < 0).any()):
        raise ValueError(f"dist of shape {tuple(dist.shape)} has negative or non-finite entries")
    sums = dist.detach().sum(dim=1)
    if bool(((sums - 1.0).abs() > _ROW_SUM_TOL).any()):
        raise ValueError(
            f"dist rows must sum to 1 (tol {_ROW_SUM_TOL}); dist of shape {tuple(dist.shape)} "
            f"has row sums {sums.tolist()}"
        )


def _check_p(p: float) -> None:
    if not (math.isfinite(p) and 0.0 <= p <= 1.0):
        raise ValueError(f"encourage percentage p must be in [0, 1], got {p}")


def _check_index(name: str, idx: torch.Tensor, shape: tuple[int, ...], high: int) -> None:
    if tuple(idx.shape) != shape:
        raise ValueError(f"{name} must have shape {shape}, got {tuple(idx.shape)}")
    if idx.dtype.is_floating_point or idx.dtype.is_complex or idx.dtype == torch.bool:
        raise ValueError(f"{name} must be an integer tensor, got {idx.dtype}")
    bad = (idx < 0) | (idx >= high)
    if bool(bad.any()):
        raise ValueError(f"{name} indices must be in [0, {high}), got {idx[bad].tolist()}")


def _log(d: torch.Tensor) -> torch.Tensor:
    return torch.log(d.clamp(min=LOG_FLOOR))


def soft_preference_loss(
    dist: torch.Tensor, preferred: torch.Tensor, rejected: torch.Tensor, p: float = 0.25
) -> torch.Tensor:
    """Eq 2, pairwise: L = -Σ_{i∈{pref,rej}} w_i log D(φ_i), w_i = sg(D(φ_i)) + p·y_i.

    y = +1 for the preferred and -1 for the rejected candidate. The paper prints
    the second weight as D(φ_2) + y(φ_2), without p: a typo, since p is the
    "encourage percentage" that sets confidence in the answer for both terms
    (and Eq 3 keeps p on every term). Mean over the batch.
    """
    _check_dist(dist)
    _check_p(p)
    b, k = dist.shape
    _check_index("preferred", preferred, (b,), k)
    _check_index("rejected", rejected, (b,), k)
    same = preferred == rejected
    if bool(same.any()):
        raise ValueError(
            "preferred must differ from rejected (the preferred clip must be one of the two "
            f"shown), got preferred={preferred[same].tolist()} rejected={rejected[same].tolist()}"
        )
    d_pref = dist.gather(1, preferred.long().unsqueeze(1)).squeeze(1)
    d_rej = dist.gather(1, rejected.long().unsqueeze(1)).squeeze(1)
    w_pref = d_pref.detach() + p
    w_rej = d_rej.detach() - p
    return -(w_pref * _log(d_pref) + w_rej * _log(d_rej)).mean()


def nway_preference_loss(
    dist: torch.Tensor, shown: torch.Tensor, chosen: torch.Tensor, p: float = 0.25
) -> torch.Tensor:
    """Eq 3, N-way: L = -Σ_{i=1..N} w_i log D(φ_i), w_i = sg(D(φ_i)) + p·y_i.

    `shown` (B, N) holds the candidate indices of the N clips shown; `chosen` (B,)
    is the position in `shown` of the clip the person picked. y = 1 for it and
    -1/(N-1) for the rest, so the p·y terms sum to zero as in Eq 2. The paper's
    inner Σ_{i=1}^{N-1} D(φ_i) reuses the outer index; we read it as D(φ_i), which
    makes N = 2 reduce exactly to Eq 2. Mean over the batch.
    """
    _check_dist(dist)
    _check_p(p)
    b, k = dist.shape
    if shown.dim() != 2 or shown.shape[0] != b:
        raise ValueError(f"shown must be (B={b}, N), got shape {tuple(shown.shape)}")
    n = shown.shape[1]
    if n < 2:
        raise ValueError(f"a preference needs N >= 2 shown candidates, got N={n}")
    _check_index("shown", shown, (b, n), k)
    _check_index("chosen", chosen, (b,), n)
    sorted_shown = shown.sort(dim=1).values
    dup = (sorted_shown[:, 1:] == sorted_shown[:, :-1]).any(dim=1)
    if bool(dup.any()):
        raise ValueError(f"shown candidates must be distinct per row, got {shown[dup].tolist()}")
    d_shown = dist.gather(1, shown.long())
    y = torch.full_like(d_shown, -1.0 / (n - 1))
    y.scatter_(1, chosen.long().unsqueeze(1), 1.0)
    w = d_shown.detach() + p * y
    return -(w * _log(d_shown)).sum(dim=1).mean()


def cross_entropy_preference_loss(dist: torch.Tensor, preferred: torch.Tensor) -> torch.Tensor:
    """The "standard CE" ablation of Fig 4(b) (§5.4): -log D(φ_preferred), mean over the batch.

    It ignores the rejected clips and treats one noisy answer as a hard label.
    """
    _check_dist(dist)
    b, k = dist.shape
    _check_index("preferred", preferred, (b,), k)
    d_pref = dist.gather(1, preferred.long().unsqueeze(1)).squeeze(1)
    return -_log(d_pref).mean()
