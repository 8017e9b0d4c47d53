import math

import numpy as np
import pytest

from core.humans.base import PreferenceAnswer
from core.humans.outcomes import ClipOutcome
from core.humans.preference import BPrefTeacher, ScriptedPreferenceTeacher
from tests.humans.clips import push, wipe

DRAWS = 2000
TOL = 0.04  # > 4 standard errors of a rate estimated from 2000 draws


def choices(
    teacher: ScriptedPreferenceTeacher | BPrefTeacher, clips: list[ClipOutcome], seed: int
) -> list[int | None]:
    rng = np.random.default_rng(seed)
    return [teacher.prefer(clips, rng).choice for _ in range(DRAWS)]


def test_perfect_teacher_always_picks_the_best() -> None:
    teacher = ScriptedPreferenceTeacher(0.0)
    assert set(choices(teacher, wipe(0.2, 0.9, 0.5), 0)) == {1}
    assert set(choices(teacher, push(0.05, 0.01), 0)) == {1}


def test_perfectly_wrong_teacher_never_picks_the_best_of_two() -> None:
    assert set(choices(ScriptedPreferenceTeacher(1.0), wipe(0.2, 0.9), 0)) == {0}


def test_mistakes_of_three_are_uniform_over_the_worse_clips() -> None:
    picks = np.array(choices(ScriptedPreferenceTeacher(1.0), wipe(0.2, 0.9, 0.5), 0))
    assert set(picks.tolist()) == {0, 2}
    assert abs((picks == 0).mean() - 0.5) < TOL


@pytest.mark.parametrize("eps", [0.1, 0.25, 0.5])
def test_empirical_flip_rate_matches_the_mistake_rate(eps: float) -> None:
    picks = np.array(choices(ScriptedPreferenceTeacher(eps), wipe(0.2, 0.9), 1))
    assert abs((picks == 0).mean() - eps) < TOL


def test_seeded_teachers_are_reproducible() -> None:
    teacher = BPrefTeacher(beta=5.0, mistake_rate=0.2)
    clips = wipe(0.4, 0.6, 0.5)
    assert choices(teacher, clips, 7) == choices(teacher, clips, 7)
    assert choices(teacher, clips, 7) != choices(teacher, clips, 8)


def test_exact_ties_and_cant_tell_are_distinct_answers() -> None:
    assert ScriptedPreferenceTeacher(0.5).prefer(wipe(0.9, 0.9, 0.1), np.random.default_rng(0)) == (
        PreferenceAnswer.tie()
    )
    bpref = BPrefTeacher(skip_threshold=0.3, equal_threshold=0.05)
    rng = np.random.default_rng(0)
    assert bpref.prefer(wipe(0.1, 0.2), rng) == PreferenceAnswer.cant_tell()
    assert bpref.prefer(wipe(0.5, 0.53), rng) == PreferenceAnswer.tie()
    assert bpref.prefer(wipe(0.5, 0.6), rng) == PreferenceAnswer.choose(1)
    assert BPrefTeacher().prefer(wipe(0.5, 0.5), rng) == PreferenceAnswer.tie()


def test_bpref_rationality_follows_bradley_terry() -> None:
    picks = np.array(choices(BPrefTeacher(beta=1.0), wipe(0.0, 1.0), 2))
    assert abs((picks == 1).mean() - math.e / (1 + math.e)) < TOL


def test_bpref_myopia_weights_late_frames() -> None:
    early = ClipOutcome("wipe", contact_in_band_fraction=1 / 3, frame_scores=(1.0, 0.0, 0.0))
    late = ClipOutcome("wipe", contact_in_band_fraction=0.3, frame_scores=(0.0, 0.0, 0.9))
    rng = np.random.default_rng(0)
    assert BPrefTeacher(gamma=1.0).prefer([early, late], rng).choice == 0
    assert BPrefTeacher(gamma=0.5).prefer([early, late], rng).choice == 1
    assert BPrefTeacher(gamma=0.5).clip_return(early) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="frame_scores"):
        BPrefTeacher().prefer([early, ClipOutcome("wipe", contact_in_band_fraction=0.3)], rng)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"beta": 0.0}, "beta"),
        ({"beta": -1.0}, "-1.0"),
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": 1.5}, "1.5"),
        ({"equal_threshold": -0.1}, "-0.1"),
        ({"skip_threshold": math.nan}, "nan"),
        ({"mistake_rate": 1.2}, "1.2"),
    ],
)
def test_bpref_parameters_are_validated(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        BPrefTeacher(**kwargs)


def test_queries_are_validated() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match=r"got -0\.5"):
        ScriptedPreferenceTeacher(-0.5)
    with pytest.raises(ValueError, match="got 1"):
        ScriptedPreferenceTeacher().prefer(wipe(0.5), rng)
    with pytest.raises(ValueError, match="same task"):
        ScriptedPreferenceTeacher().prefer([*wipe(0.5), *push(0.1)], rng)


def test_closest_candidate_teacher_prefers_the_nearest_and_errs_at_its_wrong_rate() -> None:
    from core.humans.base import QueryTruth
    from core.humans.preference import ClosestCandidateTeacher

    truth = QueryTruth((0.77, 0.78), 0.777)
    rng = np.random.default_rng(0)
    assert ClosestCandidateTeacher().prefer([], rng, truth).choice == 1
    assert ClosestCandidateTeacher(1.0).prefer([], rng, truth).choice == 0
    answers = [ClosestCandidateTeacher(0.25).prefer([], rng, truth).choice for _ in range(4000)]
    assert abs(answers.count(0) / 4000 - 0.25) < 0.03
    # With three clips "the opposite" is the farthest candidate.
    three = QueryTruth((0.5, 0.9, 0.6), 0.55)
    assert ClosestCandidateTeacher(1.0).prefer([], rng, three).choice == 1
    assert ClosestCandidateTeacher().prefer([], rng, QueryTruth((0.25, 0.75), 0.5)).kind == "tie"
    with pytest.raises(ValueError, match="truth"):
        ClosestCandidateTeacher().prefer([], rng)
