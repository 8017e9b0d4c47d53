import numpy as np
import pytest

from core.humans.feedback import DelayedFeedback, ScriptedFeedbackTeacher
from core.humans.outcomes import StepOutcome

NEW = StepOutcome(entered_unwiped=True, revisit=False, wall_bump=False, step_index=0)
REVISIT = StepOutcome(entered_unwiped=False, revisit=True, wall_bump=False, step_index=0)
BUMP = StepOutcome(entered_unwiped=False, revisit=False, wall_bump=True, step_index=0)
NOTHING = StepOutcome(entered_unwiped=False, revisit=False, wall_bump=False, step_index=0)


def step(i: int, new: bool = True) -> StepOutcome:
    return StepOutcome(entered_unwiped=new, revisit=not new, wall_bump=False, step_index=i)


def test_rules() -> None:
    teacher, rng = ScriptedFeedbackTeacher(), np.random.default_rng(0)
    assert [teacher.feedback(s, rng) for s in (NEW, REVISIT, BUMP, NOTHING)] == [1, -1, -1, 0]


def test_mistakes_flip_the_sign_and_indifference_silences() -> None:
    rng = np.random.default_rng(0)
    wrong = ScriptedFeedbackTeacher(mistake_rate=1.0)
    assert [wrong.feedback(s, rng) for s in (NEW, REVISIT, NOTHING)] == [-1, 1, 0]
    silent = ScriptedFeedbackTeacher(indifference=1.0, mistake_rate=1.0)
    assert {silent.feedback(s, rng) for s in (NEW, REVISIT, BUMP)} == {0}


def test_empirical_rates() -> None:
    teacher, rng = (
        ScriptedFeedbackTeacher(mistake_rate=0.2, indifference=0.3),
        np.random.default_rng(1),
    )
    f = np.array([teacher.feedback(NEW, rng) for _ in range(2000)])
    assert abs((f == 0).mean() - 0.3) < 0.04
    assert abs((f == -1).mean() - 0.7 * 0.2) < 0.04


def test_seeded_reproducibility() -> None:
    teacher = ScriptedFeedbackTeacher(mistake_rate=0.3, indifference=0.3)
    runs = [
        [teacher.feedback(NEW, rng) for _ in range(50)]
        for rng in (np.random.default_rng(4), np.random.default_rng(4))
    ]
    assert runs[0] == runs[1]


def test_delayed_feedback_is_attributed_to_the_earlier_step() -> None:
    rng = np.random.default_rng(0)
    stream = ScriptedFeedbackTeacher(delay=2).stream()
    steps = [step(0), step(1, new=False), step(2), step(3, new=False)]
    got = [stream.observe(s, rng) for s in steps]
    assert got == [None, None, (1, 0), (-1, 1)]
    assert len(stream) == 2
    assert stream.flush(rng) == [(1, 2), (-1, 3)]
    assert len(stream) == 0


def test_no_delay_answers_immediately_and_reset_drops_pending() -> None:
    rng = np.random.default_rng(0)
    assert DelayedFeedback(ScriptedFeedbackTeacher(), 0).observe(step(5), rng) == (1, 5)
    stream = DelayedFeedback(ScriptedFeedbackTeacher(), 3)
    stream.observe(step(0), rng)
    stream.reset()
    assert stream.flush(rng) == []


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mistake_rate": 2.0}, "2.0"),
        ({"indifference": -0.1}, "-0.1"),
        ({"delay": -1}, "-1"),
        ({"delay": 1.5}, "1.5"),
    ],
)
def test_parameters_are_validated(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ScriptedFeedbackTeacher(**kwargs)  # type: ignore[arg-type]
