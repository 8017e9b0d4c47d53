"""Alg 2's hyper-parameters, importable without torch (the server's study defaults read them)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

FinetuneLoss = Literal["soft", "ce"]
"""'soft': the paper's Eq 2 (N = 2) / Eq 3 (N > 2); 'ce': the standard cross-entropy ablation."""
Sampling = Literal["uniform", "belief", "infogain"]
Trainable = Literal["all", "head"]


@dataclass(frozen=True)
class FinetuneConfig:
    """Hyper-parameters of Alg 2."""

    num_shown: int = 2
    """N, clips per query: 2 uses Eq 2, more uses Eq 3."""
    p: float = 0.25
    """Encourage percentage of Eq 2/3 (paper §5.3)."""
    lr: float = 0.1
    """SGD step size of one preference update (plain SGD: no optimiser state to store).
    Tuned on seed 1 (20 sessions a task, perfect teacher, held-out error after 30
    steps over before): lr 0.02 / 0.05 / 0.1 / 0.2 gave cube mass 0.79 / 0.63 / 0.58 /
    0.59 and desk height 0.77 / 0.58 / 0.48 / -; moving only the output layer ('head')
    0.98 (lr 0.05) and 0.91 (lr 0.2) on cube mass. (Measured before `bias_lr`, when the
    gradient bound also counted the weights a 'head' step leaves alone.)"""
    bias_lr: float | None = 3.0
    """Step size of SI's output bias (None: `lr`), one log-offset per candidate: the part
    of SI that shifts the belief alike on every slice, so what it learns from an answer
    carries to fresh rollouts of the same world, where the trunk's change fits the
    session's own slices. Tuned on seed 1 (Fig 5's protocol, cube mass, 20 sessions,
    held-out error after 30 answers; the gradient bound covers both step sizes): bias
    lr 0.1 (= `lr`) / 3 / 10 gave 0.036 / 0.026 / 0.022 kg with the perfect teacher and
    belief queries, 0.035 / 0.023 / 0.022 with infogain queries, 0.042 / 0.030 / 0.036
    with a 25 %-wrong teacher; desk height 1.8 mm for 0.1 and 3 alike. Moving the bias
    alone (lr 0.5 / 1 / 2: 0.044 / 0.039 / 0.038 kg) is slower than moving everything."""
    loss: FinetuneLoss = "soft"
    """'soft' (Eq 2/3) or 'ce' (the standard cross-entropy ablation)."""
    max_grad_norm: float | None = 1.0
    """Bound on the L2 norm of one update's gradient (None: plain SGD). Eq 2/3's
    rejected-candidate term has gradient p / D(φ_rej) in D, so rejecting a candidate
    SI already finds improbable gives one answer an outsized step; on push sessions
    such a step saturated the tanh trunk and froze the belief on a wrong mass for the
    rest of the session. Clipping keeps each answer's step bounded (docs/learning.md)."""
    over_shown: bool = True
    """Apply Eq 2/3 to SI's belief conditioned on the shown candidates (True) or to its
    distribution over all of Φ (False, the literal reading). Over all of Φ the weights
    w_i = sg(D(φ_i)) + p·y_i leave a rejected candidate with D > p a *positive* weight,
    and the softmax then takes the mass both shown candidates gain from the unshown
    ones: with a bimodal belief (0.5 and 0.9 kg, truth 0.5) the answers "0.6 over 0.9"
    kept 0.9 at ~0.41 while the unshown truth drained to 0.01 and the estimate moved
    away. Conditioned on the pair, the same loss moves log D(φ_pref) up and
    log D(φ_rej) down by p each (per unit step), and nothing else."""
    per_slice: bool = False
    """Apply the answer to every slice's distribution (the loss is their mean) instead of
    to the session's mean distribution."""
    trainable: Trainable = "all"
    """Which of SI's weights a preference moves: 'all', or only the output layer
    ('head'), whose change shifts the belief alike on every slice of the world."""
    sampling: Sampling = "uniform"
    """'uniform': φ_i drawn uniformly from Φ (Alg 2); 'belief': from the current SI belief;
    'infogain': the N-tuple of largest expected information gain about φ under SI's
    belief and the participant's fitted answer model (`core.sysid.queries`)."""
    clip_ticks: int | None = None
    """Override of every clip's length in ticks (short clips in tests); None: the task
    table's clip rules (`TASKS[task].clip_ticks` and its meter), as people see them."""

    def __post_init__(self) -> None:
        if self.num_shown < 2:
            raise ValueError(f"a preference needs N >= 2 clips, got num_shown={self.num_shown}")
        if not 0.0 <= self.p <= 1.0:
            raise ValueError(f"encourage percentage p must be in [0, 1], got {self.p}")
        if not self.lr > 0.0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.bias_lr is not None and not self.bias_lr > 0.0:
            raise ValueError(f"bias_lr must be > 0 or None, got {self.bias_lr}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0.0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {self.max_grad_norm}")
        if self.loss not in ("soft", "ce"):
            raise ValueError(f"loss must be 'soft' or 'ce', got {self.loss!r}")
        if self.trainable not in ("all", "head"):
            raise ValueError(f"trainable must be 'all' or 'head', got {self.trainable!r}")
        if self.sampling not in ("uniform", "belief", "infogain"):
            raise ValueError(
                f"sampling must be 'uniform', 'belief' or 'infogain', got {self.sampling!r}"
            )
        if self.clip_ticks is not None and self.clip_ticks < 1:
            raise ValueError(f"clip_ticks must be >= 1 or None, got {self.clip_ticks}")
