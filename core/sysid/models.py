"""SI (distribution over Φ) and OSI (direct regression) models from trajectory slices.

Both use the paper's MLP (§5.3: 256-128-64-32, tanh) and carry their input
normalisation as buffers, so a checkpoint alone reproduces the estimates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn

from core.tasks.candidates import CandidateSet

HIDDEN: tuple[int, ...] = (256, 128, 64, 32)
"""Hidden widths of the paper's SI and OSI networks (§5.3)."""

_STD_FLOOR = 1e-6

Pooling = Literal["mean", "log_linear"]
"""How one belief is read from many slices' distributions. 'mean': their average (what
Eq 2/3 and the query rules work on). 'log_linear': their normalised geometric mean,
softmax(mean_i log D_i), each slice's evidence multiplied in, tempered by the number of
slices (they come from one episode, so they are not independent)."""

READOUT: Pooling = "log_linear"
"""How SI's estimate and mode are read (every figure, the server, the dashboard). A
read-out only: the update (Eq 2/3) and the query rules keep the mean pool, so switching
it changes what is reported, not what is learnt or asked (docs/learning.md, "Reading one
belief from many slices")."""


ANCHOR_OUTLIER = 0.1
"""The chance that the pretrained read-out is off by more than its spread says (a
uniform over Φ's range mixed into the physics' normal, `anchored_estimate`): the
lowest desks, which a rollout believing the prior never touches, are read 15-20 mm
high with a narrow spread. Chosen on tuning seed 1 from 0.01, 0.03, 0.1, 0.3 (level
on the cube mass; on the desk 3.00 vs 3.04 mm on Fig 4b's protocol, 2.21 / 1.70 vs
2.31 / 1.69 mm after 10 / 30 answers on Fig 5's, against no mixture)."""


def anchored_estimate(prior: np.ndarray, belief: np.ndarray, candidates: CandidateSet) -> float:
    """SI's estimate of φ (every figure, the server, the dashboard), from two read-outs
    of the same slices: `prior`, the pretrained SI's, and `belief`, the current SI's.

    The belief says which candidate's cell φ lies in (the φ closer to that candidate
    than to any other), with what probability: the preferences' verdict, "this one is
    closest". The physics says where inside a cell: φ ~ N(anchor, σ²), the anchor being
    `prior`'s mean (finer than Φ's spacing) and σ² what `prior` spreads beyond the least
    a belief with that mean can spread on Φ (the interpolation of its two neighbouring
    candidates): near 0 where the rollouts pin φ down (a desk's contact), wide where
    they do not (a cube's mass); mixed with a uniform over Φ's range (weight
    `ANCHOR_OUTLIER`) for an anchor that is wrong however sure. The estimate is the
    belief's expectation of φ's mean within each cell under that density: inside a
    cell the anchor stays nearly put; a cell far from it contributes its middle (for an
    inner cell, its candidate), one just past it an edge. Reading the pretrained belief
    (`belief` = `prior`) gives about the anchor. The distribution's own mean and mode
    are reported beside it (docs/learning.md, "The estimate")."""
    v = candidates.values
    p, b = np.asarray(prior, dtype=np.float64), np.asarray(belief, dtype=np.float64)
    if p.shape != v.shape or b.shape != v.shape:
        raise ValueError(f"prior {p.shape} and belief {b.shape} must both be {v.shape}")
    anchor = float(p @ v)
    k = int(np.clip(np.searchsorted(v, anchor) - 1, 0, len(v) - 2))
    least = max(anchor - v[k], 0.0) * max(v[k + 1] - anchor, 0.0)
    sigma = math.sqrt(max(float(p @ (v - anchor) ** 2) - least, 0.0))
    span = float(v[-1] - v[0])
    within = []
    for c in v:
        lo, hi = candidates.cell(c)
        mass, mean = _truncated_normal(anchor, sigma, lo, hi)
        physics = (1 - ANCHOR_OUTLIER) * mass
        outlier = ANCHOR_OUTLIER * (hi - lo) / span
        within.append((physics * mean + outlier * (lo + hi) / 2) / (physics + outlier))
    return float(b @ np.array(within) / b.sum())


def _truncated_normal(mean: float, sigma: float, lo: float, hi: float) -> tuple[float, float]:
    """P(lo <= x <= hi) and E[x | lo <= x <= hi] for x ~ N(mean, sigma²); sigma = 0 is a
    point mass at the mean (its mean conditioned on the interval: the projection)."""
    if sigma <= 1e-12 * max(hi - lo, 1e-300):
        return (1.0 if lo <= mean <= hi else 0.0), float(min(max(mean, lo), hi))
    a, b = (lo - mean) / sigma, (hi - mean) / sigma
    mass = _normal_cdf(b) - _normal_cdf(a)
    if mass < 1e-12:  # the mean far outside: the limit is the interval's nearer end
        return mass, lo if mean < lo else hi
    out = mean + sigma * (_normal_pdf(a) - _normal_pdf(b)) / mass
    return mass, float(min(max(out, lo), hi))


def _normal_pdf(z: float) -> float:
    return math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)


def _normal_cdf(z: float) -> float:
    return 0.5 * (1 + math.erf(z / math.sqrt(2)))


OSIPooling = Literal["mean", "median"]
"""How OSI's per-slice regressions become one estimate: their mean or their median."""

OSI_READOUT: OSIPooling = "median"
"""OSI's read-out, the more robust pool, so the baseline is read no worse than SI:
chosen on tuning seed 1 (Fig 4b's protocol, 24 worlds a task, held-out rollouts: desk
height 5.3 mm by the median vs 6.4 by the mean, cube mass 0.067 vs 0.100 kg)."""


def pool_slices(logits: torch.Tensor, pooling: Pooling) -> torch.Tensor:
    """One belief (1, K) from per-slice logits (B, K), pooled as `pooling` says."""
    if pooling == "log_linear":
        return torch.softmax(torch.log_softmax(logits, dim=-1).mean(dim=0, keepdim=True), dim=-1)
    if pooling != "mean":
        raise ValueError(f"pooling must be 'mean' or 'log_linear', got {pooling!r}")
    return torch.softmax(logits, dim=-1).mean(dim=0, keepdim=True)


def mlp_trunk(input_dim: int, hidden: Sequence[int] = HIDDEN) -> nn.Sequential:
    """Linear+tanh layers input_dim -> hidden[0] -> ... -> hidden[-1], shared by SI and OSI."""
    if input_dim < 1 or not hidden or any(h < 1 for h in hidden):
        raise ValueError(
            f"need input_dim >= 1 and positive hidden widths, got {input_dim}, {hidden}"
        )
    layers: list[nn.Module] = []
    width = input_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.Tanh()]
        width = h
    return nn.Sequential(*layers)


def as_tensor(
    x: ArrayLike | torch.Tensor, dtype: torch.dtype | None = torch.float32
) -> torch.Tensor:
    """Tensor of array-like input, float32 (the models' dtype) unless dtype is None."""
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x))
    return t if dtype is None else t.to(dtype)


def _moments(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    mean = x.mean(dim=0)
    std = x.std(dim=0, unbiased=False) if x.shape[0] > 1 else torch.ones_like(mean)
    # A constant feature would divide by ~0; leave it centred but unscaled.
    std = torch.where(std < _STD_FLOOR, torch.ones_like(std), std)
    return mean, std


class _SliceModel(nn.Module):
    """Common parts: the trunk, input normalisation and the checkpoint format."""

    kind: ClassVar[str]
    x_mean: torch.Tensor
    x_std: torch.Tensor

    def __init__(self, input_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.input_dim = int(input_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.trunk = mlp_trunk(self.input_dim, self.hidden)
        self.register_buffer("x_mean", torch.zeros(self.input_dim))
        self.register_buffer("x_std", torch.ones(self.input_dim))

    def _check_x(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 2 or x.shape[1] != self.input_dim or x.shape[0] < 1:
            raise ValueError(
                f"slices must be (B >= 1, {self.input_dim}), got shape {tuple(x.shape)}"
            )
        return x

    def features(self, x: ArrayLike | torch.Tensor) -> torch.Tensor:
        """Trunk output for normalised slices x (B, input_dim)."""
        xt = self._check_x(as_tensor(x))
        return self.trunk((xt - self.x_mean) / self.x_std)

    def fit_normaliser(self, x: ArrayLike | torch.Tensor) -> None:
        """Set the input mean/std from a training set of slices (B, input_dim)."""
        xt = self._check_x(as_tensor(x))
        mean, std = _moments(xt)
        self.x_mean.copy_(mean)
        self.x_std.copy_(std)

    def config(self) -> dict[str, Any]:
        """Constructor arguments, enough to rebuild the module before loading its weights."""
        return {"input_dim": self.input_dim, "hidden": list(self.hidden)}

    def to_checkpoint(self) -> dict[str, Any]:
        """A torch.save-able dict: kind, config and state_dict (weights and normalisers)."""
        return {"kind": self.kind, "config": self.config(), "state_dict": self.state_dict()}


class SIModel(_SliceModel):
    """SI: τ -> Dist(φ) over a finite candidate set Φ (paper §4.2, Alg 1 and 2)."""

    kind = "si"

    def __init__(self, input_dim: int, num_candidates: int, hidden: Sequence[int] = HIDDEN) -> None:
        if num_candidates < 2:
            raise ValueError(f"SI needs at least 2 candidates, got {num_candidates}")
        super().__init__(input_dim, hidden)
        self.num_candidates = int(num_candidates)
        self.head = nn.Linear(self.hidden[-1], self.num_candidates)

    def logits(self, x: ArrayLike | torch.Tensor) -> torch.Tensor:
        """Unnormalised scores (B, K)."""
        out: torch.Tensor = self.head(self.features(x))
        return out

    def forward(self, x: ArrayLike | torch.Tensor) -> torch.Tensor:
        """Distribution over Φ per slice, (B, K), rows summing to 1."""
        return torch.softmax(self.logits(x), dim=-1)

    def session_distribution(
        self, x: ArrayLike | torch.Tensor, pooling: Pooling = "mean"
    ) -> torch.Tensor:
        """One belief (1, K) from many slices (B, ...): by default the average of the
        per-slice distributions (what Eq 2/3 and the query rules use);
        `pooling="log_linear"`: their normalised geometric mean (the read-out, `READOUT`)."""
        return pool_slices(self.logits(x), pooling)

    def readout(
        self, x: ArrayLike | torch.Tensor, candidates: CandidateSet, pooling: Pooling = READOUT
    ) -> np.ndarray:
        """The belief (K,) over `candidates` that estimates are read from, without grad;
        read it once where both its mean and its mode are wanted."""
        if len(candidates) != self.num_candidates:
            raise ValueError(
                f"model predicts over {self.num_candidates} candidates, got {candidates!r}"
            )
        with torch.no_grad():
            out: np.ndarray = self.session_distribution(x, pooling)[0].double().numpy()
        return out

    def estimate(
        self, x: ArrayLike | torch.Tensor, candidates: CandidateSet, pooling: Pooling = READOUT
    ) -> float:
        """Point estimate of φ: the mean over Φ of the belief read with `pooling`."""
        return candidates.mean(self.readout(x, candidates, pooling))

    def mode(
        self, x: ArrayLike | torch.Tensor, candidates: CandidateSet, pooling: Pooling = READOUT
    ) -> float:
        """The most probable candidate of the belief read with `pooling`."""
        return candidates.mode(self.readout(x, candidates, pooling))

    def config(self) -> dict[str, Any]:
        return {**super().config(), "num_candidates": self.num_candidates}

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> SIModel:
        """Rebuild from `to_checkpoint()` output."""
        _check_kind(ckpt, cls.kind)
        cfg = ckpt["config"]
        model = cls(cfg["input_dim"], cfg["num_candidates"], cfg["hidden"])
        model.load_state_dict(ckpt["state_dict"])
        return model


class OSIModel(_SliceModel):
    """OSI baseline (Yu et al. 2017): the same trunk regressing φ directly."""

    kind = "osi"
    phi_mean: torch.Tensor
    phi_std: torch.Tensor

    def __init__(self, input_dim: int, hidden: Sequence[int] = HIDDEN) -> None:
        super().__init__(input_dim, hidden)
        self.head = nn.Linear(self.hidden[-1], 1)
        self.register_buffer("phi_mean", torch.zeros(()))
        self.register_buffer("phi_std", torch.ones(()))

    def forward_normalised(self, x: ArrayLike | torch.Tensor) -> torch.Tensor:
        """Prediction in normalised target units, (B,); what pretraining regresses."""
        out: torch.Tensor = self.head(self.features(x)).squeeze(-1)
        return out

    def forward(self, x: ArrayLike | torch.Tensor) -> torch.Tensor:
        """Predicted φ per slice in physical units, (B,)."""
        return self.forward_normalised(x) * self.phi_std + self.phi_mean

    def fit_target_normaliser(self, phi: ArrayLike | torch.Tensor) -> None:
        """Set phi_mean/phi_std from training targets (N,) so the head sees unit scale."""
        pt = as_tensor(phi)
        if pt.dim() != 1 or pt.shape[0] < 1:
            raise ValueError(f"phi must be (N,), got shape {tuple(pt.shape)}")
        mean, std = _moments(pt.unsqueeze(1))
        self.phi_mean.copy_(mean[0])
        self.phi_std.copy_(std[0])

    def estimate(self, x: ArrayLike | torch.Tensor, pooling: OSIPooling = OSI_READOUT) -> float:
        """Point estimate of φ: the per-slice predictions pooled by `pooling`."""
        with torch.no_grad():
            phi = self.forward(x)
        if pooling == "median":
            return float(phi.median())
        if pooling != "mean":
            raise ValueError(f"OSI pooling must be 'mean' or 'median', got {pooling!r}")
        return float(phi.mean())

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> OSIModel:
        """Rebuild from `to_checkpoint()` output."""
        _check_kind(ckpt, cls.kind)
        cfg = ckpt["config"]
        model = cls(cfg["input_dim"], cfg["hidden"])
        model.load_state_dict(ckpt["state_dict"])
        return model


def _check_kind(ckpt: dict[str, Any], kind: str) -> None:
    got = ckpt.get("kind")
    if got != kind:
        raise ValueError(f"checkpoint is of kind {got!r}, expected {kind!r}")
