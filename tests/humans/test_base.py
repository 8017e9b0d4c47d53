import re

import numpy as np
import pytest

from core.humans.base import (
    FeedbackTeacher,
    PreferenceAnswer,
    PreferenceTeacher,
    validate_feedback,
)
from core.humans.feedback import ScriptedFeedbackTeacher
from core.humans.outcomes import ClipOutcome, StepOutcome
from core.humans.preference import BPrefTeacher, ScriptedPreferenceTeacher


@pytest.mark.parametrize("f", [-1, 0, 1, np.int64(1), np.int8(-1)])
def test_validate_feedback_accepts_ints_in_the_set(f: object) -> None:
    out = validate_feedback(f)
    assert out == f and type(out) is int


@pytest.mark.parametrize("f", [True, False, 2, -2, 0.5, 1.0, "1", None, np.float64(1.0)])
def test_validate_feedback_rejects_everything_else(f: object) -> None:
    with pytest.raises(ValueError, match=r"\{-1, 0, 1\}, got " + re.escape(repr(f))):
        validate_feedback(f)


def test_answer_kinds_are_distinct() -> None:
    answers = {PreferenceAnswer.choose(1), PreferenceAnswer.tie(), PreferenceAnswer.cant_tell()}
    assert {a.kind for a in answers} == {"choice", "tie", "cant_tell"}
    assert PreferenceAnswer.choose(1).is_choice and not PreferenceAnswer.tie().is_choice
    assert PreferenceAnswer.tie().choice is None and PreferenceAnswer.cant_tell().choice is None


@pytest.mark.parametrize(
    ("kind", "choice"),
    [("choice", None), ("choice", -1), ("choice", True), ("tie", 0), ("pick", 0)],
)
def test_inconsistent_answers_are_rejected(kind: str, choice: int | None) -> None:
    with pytest.raises(ValueError):
        PreferenceAnswer(kind, choice)  # type: ignore[arg-type]


def test_clip_scores_are_higher_for_better_clips() -> None:
    assert ClipOutcome("wipe", contact_in_band_fraction=0.7).score == 0.7
    assert ClipOutcome("push", final_distance=0.02).score == -0.02
    # With the push line known: the distance from the good stop point, not the target,
    # so a push resting 3 mm past it (4 mm sideways) beats one resting on the target.
    past = ClipOutcome(
        "push", final_distance=0.0089, final_overshoot=0.008, expected_overshoot=0.005
    )
    on = ClipOutcome("push", final_distance=0.0, final_overshoot=0.0, expected_overshoot=0.005)
    assert past.score == pytest.approx(-((0.0089**2 - 0.008**2 + 0.003**2) ** 0.5))
    assert on.score == pytest.approx(-0.005) and past.score > on.score
    with pytest.raises(ValueError, match=r"got 1\.5"):
        ClipOutcome("wipe", contact_in_band_fraction=1.5)
    with pytest.raises(ValueError, match="None"):
        ClipOutcome("push")
    with pytest.raises(ValueError, match="'lift'"):
        ClipOutcome("lift", final_distance=0.1)  # type: ignore[arg-type]


def test_step_outcome_rejects_impossible_steps() -> None:
    with pytest.raises(ValueError, match="cannot both"):
        StepOutcome(entered_unwiped=True, revisit=False, wall_bump=True, step_index=0)
    with pytest.raises(ValueError, match="-1"):
        StepOutcome(entered_unwiped=False, revisit=False, wall_bump=False, step_index=-1)


def test_teachers_implement_their_roles() -> None:
    assert isinstance(ScriptedPreferenceTeacher(), PreferenceTeacher)
    assert isinstance(BPrefTeacher(), PreferenceTeacher)
    assert isinstance(ScriptedFeedbackTeacher(), FeedbackTeacher)
