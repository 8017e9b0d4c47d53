"""Simulated COACH feedback on grid-world steps, optionally delayed like a real person's."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from core.humans.base import FeedbackTeacher, check_rate, validate_feedback
from core.humans.outcomes import StepOutcome


@dataclass(frozen=True)
class ScriptedFeedbackTeacher:
    """+1 for entering an unwiped cell, -1 for a revisit or a wall bump, 0 otherwise.

    With probability `indifference` it says 0 anyway (a person not pressing), then
    with probability `mistake_rate` it flips the sign. `delay` is how many steps
    late its answers arrive; use `stream()` to get them with their attribution.
    """

    mistake_rate: float = 0.0
    indifference: float = 0.0
    delay: int = 0

    def __post_init__(self) -> None:
        check_rate("mistake_rate", self.mistake_rate)
        check_rate("indifference", self.indifference)
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 0:
            raise ValueError(f"delay must be an int >= 0 steps, got {self.delay!r}")

    def feedback(self, step: StepOutcome, rng: np.random.Generator) -> int:
        if step.revisit or step.wall_bump:
            f = -1
        elif step.entered_unwiped:
            f = 1
        else:
            f = 0
        # Draw both every call so the random stream does not depend on the step.
        silent, wrong = rng.random() < self.indifference, rng.random() < self.mistake_rate
        if silent:
            return 0
        return -f if wrong else f

    def stream(self) -> DelayedFeedback:
        """A `DelayedFeedback` queue for this teacher with its own `delay`."""
        return DelayedFeedback(self, self.delay)


class DelayedFeedback:
    """Feedback that arrives `delay` steps after the step it judges.

    Call `observe(step, rng)` once per planner step. It returns None while the
    first `delay` steps are still pending, then (f, attributed_step_index): the
    teacher's verdict and the index of the earlier step it refers to. A learner
    that credits f to the current step is what an eligibility trace (COACH's λ)
    repairs; the attributed index is ground truth for credit-assignment tests and
    for an oracle that credits the right step. `flush(rng)` drains what is still
    pending at the end of an episode.
    """

    def __init__(self, teacher: FeedbackTeacher, delay: int) -> None:
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
            raise ValueError(f"delay must be an int >= 0 steps, got {delay!r}")
        self.teacher = teacher
        self.delay = delay
        self._pending: deque[StepOutcome] = deque()

    def __len__(self) -> int:
        return len(self._pending)

    def observe(self, step: StepOutcome, rng: np.random.Generator) -> tuple[int, int] | None:
        self._pending.append(step)
        if len(self._pending) <= self.delay:
            return None
        return self._answer(self._pending.popleft(), rng)

    def flush(self, rng: np.random.Generator) -> list[tuple[int, int]]:
        out = [self._answer(s, rng) for s in self._pending]
        self._pending.clear()
        return out

    def reset(self) -> None:
        """Drop pending steps (a new episode without late answers from the last one)."""
        self._pending.clear()

    def _answer(self, step: StepOutcome, rng: np.random.Generator) -> tuple[int, int]:
        return validate_feedback(self.teacher.feedback(step, rng)), step.step_index
