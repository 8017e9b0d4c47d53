"""Alg 2: fine-tune SI from preferences between clips of π_actual under candidate φ.

One session has a true φ that the model never sees. Each step:
1. sample N distinct candidates φ_i from Φ (`propose`),
2. run the controller conditioned on each φ_i in the true environment, every
   clip from the same start state (`run_clips`, through the one clip pipeline
   `core.clips.run_preference_clip`), summarised as a `ClipOutcome`
   (what a person can see),
3. ask a teacher which clip looks right,
4. update SI with Eq 2 (N = 2) / Eq 3 (N > 2), or CE for the ablation, on the
   session's own slices (`apply_preference`).

`apply_preference` is the single-step update the web server calls with a stored
answer; `PreferenceSession` wraps the loop for simulated teachers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from core.clips.preference import run_preference_clip
from core.envs import TaskEnv
from core.humans.base import PreferenceAnswer, PreferenceTeacher, QueryTruth
from core.humans.outcomes import ClipOutcome
from core.policy.controller import LowLevelController
from core.sysid.config import FinetuneConfig, FinetuneLoss, Trainable
from core.sysid.models import SIModel, anchored_estimate
from core.sysid.queries import AnswerModelFit, select_query
from core.sysid.training import finetune_step
from core.tasks.candidates import CandidateSet
from core.types import FloatArray


def finetune_optimizer(
    model: SIModel, lr: float, trainable: Trainable = "all", bias_lr: float | None = None
) -> torch.optim.Optimizer:
    """Plain SGD over SI's weights (or only its output layer): stateless, so a server can
    rebuild it per answer. `bias_lr` (None: `lr`) is the step size of the output layer's
    bias, the one log-offset per candidate that shifts the belief alike on every slice
    (`FinetuneConfig.bias_lr`)."""
    params = list(model.head.parameters() if trainable == "head" else model.parameters())
    if bias_lr is None:
        return torch.optim.SGD(params, lr=lr)
    bias = model.head.bias
    rest = [q for q in params if q is not bias]
    groups: list[dict[str, Any]] = [{"params": rest}, {"params": [bias], "lr": bias_lr}]
    return torch.optim.SGD(groups, lr=lr)


def apply_preference(
    model: SIModel,
    slices: FloatArray | torch.Tensor,
    shown: Sequence[int],
    answer: PreferenceAnswer,
    *,
    loss: FinetuneLoss = "soft",
    p: float = 0.25,
    lr: float = 0.1,
    bias_lr: float | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    max_grad_norm: float | None = None,
    over_shown: bool = True,
    per_slice: bool = False,
) -> float | None:
    """One Alg 2 update of `model` from one answered query; the server's entry point.

    `shown` are the candidate indices (into Φ) of the clips in the order shown,
    `answer.choice` the position in `shown` the person picked. A tie or "can't
    tell" carries no preference: nothing changes and None is returned. Otherwise
    returns the loss value before the step.
    """
    n = len(shown)
    if n < 2:
        raise ValueError(f"a preference needs N >= 2 shown candidates, got shown={list(shown)}")
    if len(set(shown)) != n:
        raise ValueError(f"shown candidates must be distinct, got {list(shown)}")
    bad = [i for i in shown if not 0 <= int(i) < model.num_candidates]
    if bad:
        raise ValueError(
            f"shown candidates {bad} are not indices of the model's "
            f"{model.num_candidates} candidates"
        )
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"encourage percentage p must be in [0, 1], got {p}")
    if not answer.is_choice:
        return None
    assert answer.choice is not None
    if answer.choice >= n:
        raise ValueError(
            f"the answer picks clip {answer.choice}, but only {n} clips were shown "
            f"(candidates {list(shown)})"
        )
    opt = optimizer if optimizer is not None else finetune_optimizer(model, lr, bias_lr=bias_lr)
    return finetune_step(
        model,
        opt,
        slices,
        [int(i) for i in shown],
        answer.choice,
        loss,
        p,
        max_grad_norm,
        over_shown,
        per_slice,
    )


def apply_preferred_candidate(
    model: SIModel,
    slices: FloatArray | torch.Tensor,
    shown: Sequence[int],
    preferred: int,
    **kwargs: object,
) -> float | None:
    """As `apply_preference`, naming the preferred *candidate index* instead of a position.

    A preferred candidate that is not among `shown` is a ValueError naming both.
    """
    if preferred not in list(shown):
        raise ValueError(f"preferred candidate {preferred} was not shown (shown={list(shown)})")
    return apply_preference(
        model,
        slices,
        shown,
        PreferenceAnswer.choose(list(shown).index(preferred)),
        **kwargs,  # type: ignore[arg-type]
    )


@dataclass
class StepRecord:
    """What one preference step showed, what the teacher said, and the estimate after."""

    shown: list[int]
    outcomes: list[ClipOutcome]
    answer: PreferenceAnswer
    loss: float | None
    estimate: float


@dataclass
class PreferenceSession:
    """Alg 2 for one session with hidden true φ: propose, run clips, ask, update.

    `slices` are the session's own trajectory slices (what SI estimates from);
    `controller` is π_actual (or P). The model is updated in place.
    """

    model: SIModel
    candidates: CandidateSet
    env: TaskEnv
    controller: LowLevelController
    true_phi: float
    slices: FloatArray
    cfg: FinetuneConfig = field(default_factory=FinetuneConfig)
    history: list[StepRecord] = field(default_factory=list)
    answer_fit: AnswerModelFit = field(default_factory=AnswerModelFit)
    """The teacher's answer model as fitted from this session's answers so far."""

    def __post_init__(self) -> None:
        if len(self.candidates) != self.model.num_candidates:
            raise ValueError(
                f"model predicts over {self.model.num_candidates} candidates, "
                f"got {self.candidates!r}"
            )
        if self.cfg.num_shown > len(self.candidates):
            raise ValueError(
                f"cannot show {self.cfg.num_shown} distinct candidates out of "
                f"{len(self.candidates)}"
            )
        self._optimizer = finetune_optimizer(
            self.model, self.cfg.lr, self.cfg.trainable, self.cfg.bias_lr
        )
        # The start model's read-out, which every later estimate is anchored on.
        self.prior = self.model.readout(self.slices, self.candidates)

    def estimate(self) -> float:
        """SI's current point estimate of φ from the session's slices (`anchored_estimate`)."""
        belief = self.model.readout(self.slices, self.candidates)
        return anchored_estimate(self.prior, belief, self.candidates)

    def belief(self) -> FloatArray:
        with torch.no_grad():
            return self.model.session_distribution(self.slices)[0].double().numpy()

    def propose(self, rng: np.random.Generator) -> list[int]:
        """Alg 2 line 2: N distinct candidate indices (`core.sysid.queries.select_query`:
        uniformly, from the belief, or by information gain)."""
        return select_query(
            self.belief(),
            self.candidates.values,
            self.cfg.num_shown,
            self.cfg.sampling,
            rng,
            self.answer_fit.model(),
        )

    def run_clips(self, shown: Sequence[int], seed: int) -> list[ClipOutcome]:
        """Alg 2 line 2-3: one clip per shown candidate, all from the same start (seed)."""
        return [
            run_preference_clip(
                self.env,
                self.controller,
                self.true_phi,
                float(self.candidates.values[i]),
                seed,
                max_ticks=self.cfg.clip_ticks,
            ).outcome
            for i in shown
        ]

    def step(self, teacher: PreferenceTeacher, rng: np.random.Generator) -> StepRecord:
        """One full Alg 2 iteration with a simulated teacher.

        The clips run only for a teacher that watches them (`teacher.needs_clips`); the
        paper's faked human answers from the candidates and the true φ alone."""
        shown = self.propose(rng)
        clip_seed = int(rng.integers(2**31 - 1))
        outcomes = self.run_clips(shown, clip_seed) if teacher.needs_clips else []
        truth = QueryTruth(tuple(float(self.candidates.values[i]) for i in shown), self.true_phi)
        answer = teacher.prefer(outcomes, rng, truth)
        self.answer_fit.update(self.belief(), self.candidates.values, shown, answer)
        loss = apply_preference(
            self.model,
            self.slices,
            shown,
            answer,
            loss=self.cfg.loss,
            p=self.cfg.p,
            optimizer=self._optimizer,
            max_grad_norm=self.cfg.max_grad_norm,
            over_shown=self.cfg.over_shown,
            per_slice=self.cfg.per_slice,
        )
        record = StepRecord(shown, outcomes, answer, loss, self.estimate())
        self.history.append(record)
        return record
