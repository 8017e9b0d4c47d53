"""Pretraining (Alg 1) and preference fine-tuning (Alg 2, line 5) of the SI/OSI models."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import ArrayLike

from core.sysid.config import FinetuneLoss
from core.sysid.losses import (
    cross_entropy_preference_loss,
    nway_preference_loss,
    soft_preference_loss,
)
from core.sysid.models import OSIModel, SIModel, as_tensor


@dataclass(frozen=True)
class PretrainConfig:
    """Hyper-parameters of Alg 1 (supervised pretraining on simulated (τ, φ) pairs)."""

    epochs: int = 50
    """Full passes over the dataset; one loss value is reported per epoch."""
    batch_size: int = 64
    """Slices per Adam step (Alg 1's l); the last batch of an epoch may be smaller."""
    lr: float = 1e-3
    """Adam learning rate (Alg 1's α)."""
    weight_decay: float = 0.0
    """Adam L2 penalty on the weights; the paper names none, so 0 by default."""
    seed: int = 0
    """Seeds shuffling when no rng is passed, so a config alone reproduces a run."""
    fit_normaliser: bool = True
    """Refit the model's input (and OSI target) normalisation on this dataset first."""

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1:
            raise ValueError(
                f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}"
            )
        if not self.lr > 0.0 or self.weight_decay < 0.0:
            raise ValueError(
                f"need lr > 0 and weight_decay >= 0, got {self.lr}, {self.weight_decay}"
            )


def torch_generator(rng: np.random.Generator) -> torch.Generator:
    """A torch.Generator seeded from `rng`, so numpy-seeded runs shuffle reproducibly."""
    return torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))


def _fit(
    model: torch.nn.Module,
    n: int,
    batch_loss: Callable[[torch.Tensor], torch.Tensor],
    cfg: PretrainConfig,
    rng: np.random.Generator | None,
) -> list[float]:
    gen = torch_generator(rng if rng is not None else np.random.default_rng(cfg.seed))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    model.train()
    losses = []
    for _ in range(cfg.epochs):
        order = torch.randperm(n, generator=gen)
        total = 0.0
        for start in range(0, n, cfg.batch_size):
            idx = order[start : start + cfg.batch_size]
            loss = batch_loss(idx)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / n)
    model.eval()
    return losses


def _check_rows(x: torch.Tensor, target: torch.Tensor, name: str) -> None:
    if x.dim() != 2 or target.shape != (x.shape[0],) or x.shape[0] < 1:
        raise ValueError(
            f"x must be (N, D) and {name} (N,), got {tuple(x.shape)} and {tuple(target.shape)}"
        )


def pretrain_si(
    model: SIModel,
    x: ArrayLike | torch.Tensor,
    phi_index: ArrayLike | torch.Tensor,
    cfg: PretrainConfig,
    rng: np.random.Generator | None = None,
) -> list[float]:
    """Alg 1: MSE between the predicted distribution and the one-hot true candidate.

    MSE (not CE) as the paper specifies; it keeps the pretrained distribution soft,
    which leaves room for preferences to move it. `phi_index` is either (N,) candidate
    indices or (N, K) target distributions (continuous φ between two candidates:
    `core.sysid.slices.candidate_targets`). Returns per-epoch mean losses.
    """
    xt = as_tensor(x)
    it = as_tensor(phi_index, dtype=None)
    if it.dim() == 2 and it.dtype.is_floating_point:
        if tuple(it.shape) != (xt.shape[0], model.num_candidates) or bool(
            ((it.sum(dim=1) - 1.0).abs() > 1e-4).any() | (it < 0).any()
        ):
            raise ValueError(
                f"target distributions must be ({xt.shape[0]}, {model.num_candidates}) rows "
                f"of probabilities, got shape {tuple(it.shape)}"
            )
        if cfg.fit_normaliser:
            model.fit_normaliser(xt)
        dist_target = it.float()

        def dist_loss(idx: torch.Tensor) -> torch.Tensor:
            return torch.nn.functional.mse_loss(model(xt[idx]), dist_target[idx])

        return _fit(model, xt.shape[0], dist_loss, cfg, rng)
    _check_rows(xt, it, "phi_index")
    if it.dtype.is_floating_point or bool(((it < 0) | (it >= model.num_candidates)).any()):
        raise ValueError(
            f"phi_index must be integers in [0, {model.num_candidates}), got dtype {it.dtype} "
            f"range [{it.min().item()}, {it.max().item()}]"
        )
    if cfg.fit_normaliser:
        model.fit_normaliser(xt)
    target = torch.nn.functional.one_hot(it.long(), model.num_candidates).float()

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.mse_loss(model(xt[idx]), target[idx])

    return _fit(model, xt.shape[0], batch_loss, cfg, rng)


def pretrain_osi(
    model: OSIModel,
    x: ArrayLike | torch.Tensor,
    phi: ArrayLike | torch.Tensor,
    cfg: PretrainConfig,
    rng: np.random.Generator | None = None,
) -> list[float]:
    """OSI baseline: MSE regression of normalised φ. Returns per-epoch mean losses."""
    xt, pt = as_tensor(x), as_tensor(phi)
    _check_rows(xt, pt, "phi")
    if cfg.fit_normaliser:
        model.fit_normaliser(xt)
        model.fit_target_normaliser(pt)
    target = (pt - model.phi_mean) / model.phi_std

    def batch_loss(idx: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.mse_loss(model.forward_normalised(xt[idx]), target[idx])

    return _fit(model, xt.shape[0], batch_loss, cfg, rng)


def finetune_step(
    model: SIModel,
    optimizer: torch.optim.Optimizer,
    x: ArrayLike | torch.Tensor,
    shown: Sequence[int],
    chosen: int,
    loss: FinetuneLoss = "soft",
    p: float = 0.25,
    max_grad_norm: float | None = None,
    over_shown: bool = True,
    per_slice: bool = False,
) -> float:
    """Alg 2, line 5: one gradient step on one answered preference.

    `x` (S, D) are slices from the clip(s) of the session; their mean distribution
    (1, K) is the belief D the preference corrects. `shown` are the candidate
    indices of the clips shown, `chosen` the position in `shown` the person picked.
    Ties and "can't tell" carry no preference: callers skip the update.
    `max_grad_norm` (optional) rescales the gradient to at most that L2 norm before
    the step, so that one answer moves SI by a bounded amount (see FinetuneConfig).
    `over_shown` (soft loss): Eq 2/3 is applied to the belief conditioned on the shown
    candidates, D(φ_i) / Σ_shown D, so an answer moves mass between the candidates it
    compared and leaves the others' alone (see FinetuneConfig.over_shown).
    """
    if loss not in ("soft", "ce"):
        raise ValueError(f"loss must be 'soft' or 'ce', got {loss!r}")
    shown_t = torch.as_tensor(list(shown), dtype=torch.long).unsqueeze(0)
    if shown_t.shape[1] < 2:
        raise ValueError(f"a preference needs N >= 2 shown candidates, got {list(shown)}")
    if not 0 <= chosen < shown_t.shape[1]:
        raise ValueError(f"chosen must be a position in shown {list(shown)}, got {chosen}")
    chosen_t = torch.tensor([chosen], dtype=torch.long)
    model.train()
    if per_slice:
        # The answer applied to every slice's own distribution (the loss is their mean).
        dist = model(x)
        shown_t = shown_t.expand(dist.shape[0], -1)
        chosen_t = chosen_t.expand(dist.shape[0])
    else:
        dist = model.session_distribution(x)
    if loss == "ce":
        value = cross_entropy_preference_loss(dist, shown_t[:, chosen])
    elif over_shown:
        pair = dist.gather(1, shown_t)
        pair = pair / pair.sum(dim=1, keepdim=True)
        local = torch.arange(shown_t.shape[1]).unsqueeze(0).expand(shown_t.shape[0], -1)
        if shown_t.shape[1] == 2:
            value = soft_preference_loss(pair, local[:, chosen], local[:, 1 - chosen], p)
        else:
            value = nway_preference_loss(pair, local, chosen_t, p)
    elif shown_t.shape[1] == 2:
        rejected = shown_t[:, 1 - chosen]
        value = soft_preference_loss(dist, shown_t[:, chosen], rejected, p)
    else:
        value = nway_preference_loss(dist, shown_t, chosen_t, p)
    optimizer.zero_grad()
    value.backward()
    if max_grad_norm is not None:
        if not max_grad_norm > 0.0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {max_grad_norm}")
        # Only what this optimiser moves counts toward the bound.
        moved = [q for group in optimizer.param_groups for q in group["params"]]
        torch.nn.utils.clip_grad_norm_(moved, max_grad_norm)
    optimizer.step()
    model.eval()
    return float(value.detach())
