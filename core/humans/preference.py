"""Simulated preference teachers.

- `ClosestCandidateTeacher`: the paper's faked human (Fig 4b, Fig 5). It prefers the
  clip whose candidate is closest to the true φ and, with probability w (the "wrong
  level"), answers the opposite (with N > 2 clips: the farthest candidate).
- `ScriptedPreferenceTeacher`: the visible-outcome teacher. It judges what a person
  sees in the clips (`ClipOutcome.score`: in-band contact and press force, or the
  cube's final distance to the target), with a mistake rate ε.
- `BPrefTeacher`: B-Pref's model (Lee et al. 2021) over the visible outcomes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from core.humans.base import PreferenceAnswer, QueryTruth, check_rate
from core.humans.outcomes import ClipOutcome


def _check_outcomes(outcomes: Sequence[ClipOutcome]) -> None:
    if len(outcomes) < 2:
        raise ValueError(f"a preference needs at least 2 clips, got {len(outcomes)}")
    tasks = {o.task for o in outcomes}
    if len(tasks) != 1:
        raise ValueError(f"clips of one query must show the same task, got {sorted(tasks)}")


def _sole_best(values: np.ndarray, best: float) -> int | None:
    """The index of the one entry equal to `best`, or None when several are (a tie)."""
    at = np.flatnonzero(values == best)
    return None if at.size > 1 else int(at[0])


def _maybe_mistake(choice: int, n: int, eps: float, rng: np.random.Generator) -> int:
    """With probability eps, replace `choice` by one of the other clips, uniformly."""
    if rng.random() >= eps:
        return choice
    other = int(rng.integers(n - 1))
    return other if other < choice else other + 1


@dataclass(frozen=True)
class ClosestCandidateTeacher:
    """The paper's faked human: the candidate closest to the true φ wins; with
    probability `wrong_rate` the answer is the opposite (the farthest candidate, which
    with two clips is the other one). Equally close candidates give a "tie"."""

    wrong_rate: float = 0.0
    needs_clips: ClassVar[bool] = False

    def __post_init__(self) -> None:
        check_rate("wrong_rate", self.wrong_rate)

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer:
        if truth is None:
            raise ValueError("the closest-candidate teacher needs the query's truth")
        gaps = np.abs(np.asarray(truth.candidates) - truth.true_phi)
        best = _sole_best(gaps, gaps.min())
        if best is None:
            return PreferenceAnswer.tie()
        if rng.random() < self.wrong_rate:
            return PreferenceAnswer.choose(int(np.argmax(gaps)))
        return PreferenceAnswer.choose(best)


@dataclass(frozen=True)
class ScriptedPreferenceTeacher:
    """Picks the best-scoring clip, except with probability `mistake_rate` a worse one.

    Several clips sharing the best score exactly give a "tie".
    """

    mistake_rate: float = 0.0
    needs_clips: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_rate("mistake_rate", self.mistake_rate)

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer:
        _check_outcomes(outcomes)
        scores = np.array([o.score for o in outcomes])
        best = _sole_best(scores, scores.max())
        if best is None:
            return PreferenceAnswer.tie()
        return PreferenceAnswer.choose(_maybe_mistake(best, len(outcomes), self.mistake_rate, rng))


@dataclass(frozen=True)
class BPrefTeacher:
    """The B-Pref simulated teacher (Lee et al. 2021) over clip scores.

    beta: rationality of Bradley-Terry sampling, P(i) ∝ exp(beta·R_i); inf picks the best.
    gamma: myopia; with per-frame scores R = Σ_t gamma^(T-1-t) r_t weights late frames more.
    skip_threshold: "can't tell" when even the best R is below it (in score units:
        for push, scores are -metres, so e.g. -0.1 skips when no clip ends within 10 cm).
    equal_threshold: "tie" when the best and second-best R differ by less than it.
    mistake_rate: after sampling, probability of switching to another clip uniformly.
    """

    beta: float = math.inf
    gamma: float = 1.0
    skip_threshold: float = -math.inf
    equal_threshold: float = 0.0
    mistake_rate: float = 0.0
    needs_clips: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if math.isnan(self.beta) or self.beta <= 0.0:
            raise ValueError(f"beta must be > 0 (inf for a deterministic teacher), got {self.beta}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if math.isnan(self.skip_threshold) or self.skip_threshold == math.inf:
            raise ValueError(
                f"skip_threshold must be a number below inf, got {self.skip_threshold}"
            )
        if not (math.isfinite(self.equal_threshold) and self.equal_threshold >= 0.0):
            raise ValueError(f"equal_threshold must be finite and >= 0, got {self.equal_threshold}")
        check_rate("mistake_rate", self.mistake_rate)

    def clip_return(self, outcome: ClipOutcome) -> float:
        """The myopic return of a clip, or its score when it has no per-frame scores."""
        if outcome.frame_scores is None:
            return outcome.score
        r = np.asarray(outcome.frame_scores)
        weights = self.gamma ** np.arange(r.size - 1, -1, -1, dtype=np.float64)
        return float(weights @ r)

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer:
        _check_outcomes(outcomes)
        if len({o.frame_scores is None for o in outcomes}) != 1:
            raise ValueError("either all clips of a query carry frame_scores or none do")
        returns = np.array([self.clip_return(o) for o in outcomes])
        top, second = np.sort(returns)[::-1][:2]
        if top < self.skip_threshold:
            return PreferenceAnswer.cant_tell()
        if top - second < self.equal_threshold:
            return PreferenceAnswer.tie()
        if math.isinf(self.beta):
            best = _sole_best(returns, top)
            if best is None:
                return PreferenceAnswer.tie()
            choice = best
        else:
            logits = self.beta * (returns - top)
            probs = np.exp(logits) / np.exp(logits).sum()
            choice = int(rng.choice(len(outcomes), p=probs))
        return PreferenceAnswer.choose(
            _maybe_mistake(choice, len(outcomes), self.mistake_rate, rng)
        )
