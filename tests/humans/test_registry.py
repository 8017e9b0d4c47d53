import math

import pytest

from core.humans.feedback import ScriptedFeedbackTeacher
from core.humans.preference import (
    BPrefTeacher,
    ClosestCandidateTeacher,
    ScriptedPreferenceTeacher,
)
from core.humans.registry import make_feedback_teacher, make_preference_teacher


def test_preference_specs() -> None:
    assert make_preference_teacher("perfect") == ClosestCandidateTeacher(0.0)
    assert make_preference_teacher("wrong:0.25") == ClosestCandidateTeacher(0.25)
    assert make_preference_teacher("visible") == ScriptedPreferenceTeacher(0.0)
    assert make_preference_teacher("visible:0.1") == ScriptedPreferenceTeacher(0.1)
    assert make_preference_teacher("mistake:0.25") == ScriptedPreferenceTeacher(0.25)
    assert make_preference_teacher("bpref:beta=1,gamma=0.99,skip=0.0,equal=0.05,eps=0.1") == (
        BPrefTeacher(
            beta=1.0, gamma=0.99, skip_threshold=0.0, equal_threshold=0.05, mistake_rate=0.1
        )
    )
    assert make_preference_teacher("bpref") == BPrefTeacher()
    assert make_preference_teacher(" bpref:beta=inf, eps=0.2 ").beta == math.inf  # type: ignore[union-attr]


def test_feedback_specs() -> None:
    assert make_feedback_teacher("perfect") == ScriptedFeedbackTeacher()
    assert make_feedback_teacher("mistake:0.1") == ScriptedFeedbackTeacher(mistake_rate=0.1)
    assert make_feedback_teacher("scripted:eps=0.1,indifference=0.2,delay=2") == (
        ScriptedFeedbackTeacher(mistake_rate=0.1, indifference=0.2, delay=2)
    )


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("oracle", "unknown preference teacher spec 'oracle'"),
        ("perfect:0.1", "unknown preference teacher spec"),
        ("mistake:", "mistake='' is not a number"),
        ("mistake:abc", "'abc' is not a number"),
        ("mistake:1.5", "mistake_rate must be in \\[0, 1\\], got 1.5"),
        ("bpref:beta=1,temp=2", "unknown key 'temp'"),
        ("bpref:beta", "expected key=value, got 'beta'"),
        ("bpref:beta=1,beta=2", "key 'beta' given twice"),
        ("bpref:gamma=2", "gamma must be in \\(0, 1\\], got 2.0"),
    ],
)
def test_bad_preference_specs(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_preference_teacher(spec)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("noisy", "unknown feedback teacher spec 'noisy'"),
        ("scripted:delay=1.5", "delay='1.5' is not an integer"),
        ("scripted:eps=0.1,lag=2", "unknown key 'lag'"),
    ],
)
def test_bad_feedback_specs(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_feedback_teacher(spec)
