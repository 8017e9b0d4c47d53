"""Answer types and the two teacher roles (feedback on steps, preferences over clips)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from core.humans.outcomes import ClipOutcome, StepOutcome

AnswerKind = Literal["choice", "tie", "cant_tell"]

FEEDBACK_VALUES: tuple[int, ...] = (-1, 0, 1)
"""COACH feedback f ∈ {-1, 0, 1} (paper §4.1): discourage, indifferent, encourage."""


@dataclass(frozen=True)
class PreferenceAnswer:
    """A person's answer to "which clip looks right?".

    "tie" (the clips look equally good) and "cant_tell" (none is judgeable) are
    kept apart from a choice: neither is a preference, and studies count them.
    """

    kind: AnswerKind
    choice: int | None = None
    """Index into the shown clips; set only when kind == "choice"."""

    def __post_init__(self) -> None:
        if self.kind == "choice":
            c = self.choice
            if isinstance(c, bool) or not isinstance(c, int | np.integer) or c < 0:
                raise ValueError(f"a choice needs a clip index >= 0, got {c!r}")
            object.__setattr__(self, "choice", int(c))
        elif self.kind in ("tie", "cant_tell"):
            if self.choice is not None:
                raise ValueError(f"a {self.kind!r} answer has no choice, got {self.choice!r}")
        else:
            raise ValueError(f"kind must be 'choice', 'tie' or 'cant_tell', got {self.kind!r}")

    @classmethod
    def choose(cls, i: int) -> PreferenceAnswer:
        return cls("choice", i)

    @classmethod
    def tie(cls) -> PreferenceAnswer:
        return cls("tie")

    @classmethod
    def cant_tell(cls) -> PreferenceAnswer:
        return cls("cant_tell")

    @property
    def is_choice(self) -> bool:
        return self.kind == "choice"


def validate_feedback(f: object) -> int:
    """Return `f` as an int if it is -1, 0 or 1; otherwise raise ValueError.

    Strict on purpose: True, 1.0, "1" and numpy floats are rejected, so a UI or
    client bug cannot pass as valid feedback. numpy integers are accepted.
    """
    if isinstance(f, int | np.integer) and not isinstance(f, bool) and int(f) in FEEDBACK_VALUES:
        return int(f)
    allowed = ", ".join(map(str, FEEDBACK_VALUES))
    raise ValueError(f"feedback must be an int in {{{allowed}}}, got {f!r}")


def check_rate(name: str, value: float) -> None:
    """Probabilities in the teacher models (ε, indifference) must lie in [0, 1]."""
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value}")


@dataclass(frozen=True)
class QueryTruth:
    """What the simulation knows about a query and a person does not: the φ each clip's
    controller believed (in the order shown) and the world's true φ. Only the paper's
    faked human (`ClosestCandidateTeacher`) reads it."""

    candidates: tuple[float, ...]
    true_phi: float

    def __post_init__(self) -> None:
        values = (*self.candidates, self.true_phi)
        if len(self.candidates) < 2 or not all(math.isfinite(v) for v in values):
            raise ValueError(
                f"a query truth needs >= 2 finite candidates and a finite true φ, got {self}"
            )


@runtime_checkable
class PreferenceTeacher(Protocol):
    """Answers which of 2..N clips looks right (Alg 2, line 4).

    `needs_clips` is False for a teacher that answers from the query's truth alone, so
    a simulation need not run the clips for it."""

    @property
    def needs_clips(self) -> bool: ...

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer: ...


@runtime_checkable
class FeedbackTeacher(Protocol):
    """Judges one planner step with f ∈ {-1, 0, 1} (Eq 1)."""

    def feedback(self, step: StepOutcome, rng: np.random.Generator) -> int: ...
