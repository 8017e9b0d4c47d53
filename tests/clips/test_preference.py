"""Preference clips: π_actual believing one candidate φ_i, run and filmed from a seeded start.

`run_preference_clip` replaced the builder that took a caller's reset function and a
list of candidates: each clip now resets the env itself from (true φ, seed), so clips
of one query share their start state by construction, and the clip's length and end
come from the task table instead of a `ticks` argument.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import pytest

from core.clips import PreferenceCamera, PreferenceRun, run_preference_clip
from core.envs import PUSH_SUCCESS_DISTANCE, PushEnv, TaskEnv, WipeEnv
from core.humans.outcomes import PUSH_GOOD_STOP
from core.policy.controller import ExpertController
from core.render.encode import Clip
from core.render.renderer import ClipRenderer
from core.tasks import TASKS
from core.tasks.push import PUSH_REST_TICKS
from tests.clips.video import decoded_frames

EXPERT = ExpertController()


@pytest.fixture(scope="module")
def wipe_env() -> Iterator[WipeEnv]:
    env = WipeEnv()
    yield env
    env.close()


@pytest.fixture(scope="module")
def push_env() -> Iterator[PushEnv]:
    env = PushEnv()
    yield env
    env.close()


def film(
    renderer: ClipRenderer,
    env: TaskEnv,
    true_phi: float,
    candidate: float,
    seed: int,
    max_ticks: int | None = None,
) -> tuple[Clip, PreferenceRun]:
    with renderer.writer() as writer:
        run = run_preference_clip(
            env,
            EXPERT,
            true_phi,
            candidate,
            seed,
            on_tick=PreferenceCamera(renderer, writer),
            max_ticks=max_ticks,
        )
        return writer.finish(), run


def test_wipe_clips_of_one_seed_share_a_start_state(
    renderer: ClipRenderer, wipe_env: WipeEnv
) -> None:
    (wrong_clip, wrong), (right_clip, right) = (
        film(renderer, wipe_env, 0.81, phi, seed=3, max_ticks=20) for phi in (0.76, 0.81)
    )
    assert (wrong.candidate, right.candidate) == (0.76, 0.81)
    # The same seeded start: the first observation is the same whatever φ is believed.
    np.testing.assert_array_equal(wrong.observations[0], right.observations[0])
    # The rendered first frames (the posters) are identical; decoded, they differ only
    # by x264's rate control, which looks ahead at the frames that follow.
    assert wrong_clip.poster_png == right_clip.poster_png
    first = [decoded_frames(c.path)[0].astype(int) for c in (wrong_clip, right_clip)]
    assert np.abs(first[0] - first[1]).mean() < 2.0
    assert wrong_clip.path != right_clip.path
    for clip, run in ((wrong_clip, wrong), (right_clip, right)):
        assert run.ticks == 20 and run.observations.shape[0] == 20
        assert run.actions.shape == (20, 3)
        assert clip.n_frames == run.ticks + 1  # 20 fps: the start, then every tick
        o = run.outcome
        assert o.task == "wipe" and o.final_distance is None
        assert o.contact_in_band_fraction is not None and o.force_deviation is not None
        assert o.frame_scores is not None and len(o.frame_scores) == run.ticks
        assert math.fsum(o.frame_scores) == pytest.approx(o.contact_in_band_fraction)
    # Believing the desk 5 cm low, the expert presses far too hard: further from the
    # force bar's nominal mark, and the clip scores lower.
    assert wrong.outcome.force_deviation > right.outcome.force_deviation  # type: ignore[operator]
    assert right.outcome.score > wrong.outcome.score


def test_a_wipe_clip_runs_the_task_tables_fixed_length(wipe_env: WipeEnv) -> None:
    run = run_preference_clip(wipe_env, EXPERT, 0.81, 0.8, 0)
    assert TASKS["wipe"].clip_ticks == 60
    assert run.ticks == 60  # 3 s, whatever happens: the meter never ends a wipe clip
    assert run.outcome.frame_scores is not None and len(run.outcome.frame_scores) == 60


def test_push_clips_report_the_cube_distance(renderer: ClipRenderer, push_env: PushEnv) -> None:
    for phi in (0.2, 2.0):
        clip, run = film(renderer, push_env, 0.5, phi, seed=1, max_ticks=8)
        o = run.outcome
        assert o.task == "push" and o.final_distance is not None and o.force_deviation is None
        assert o.contact_in_band_fraction is None
        assert o.frame_scores is not None and len(o.frame_scores) == run.ticks == 8
        assert o.frame_scores[-1] == -o.final_distance
        # Scored from the good stop point on the push line, not from the target.
        assert o.final_overshoot is not None and o.expected_overshoot == PUSH_GOOD_STOP
        lateral_sq = o.final_distance**2 - o.final_overshoot**2
        expected = -((max(lateral_sq, 0.0) + (o.final_overshoot - PUSH_GOOD_STOP) ** 2) ** 0.5)
        assert o.score == pytest.approx(expected)
        assert clip.n_frames == run.ticks + 1


def test_a_push_clip_runs_past_success_until_cube_and_tool_rest(push_env: PushEnv) -> None:
    success: list[bool] = []

    def watch(env: TaskEnv, info: Mapping[str, Any] | None, last: bool) -> None:
        if info is not None:
            success.append(bool(info["is_success"]))

    run = run_preference_clip(push_env, EXPERT, 0.5, 0.5, 0, on_tick=watch)
    assert len(success) == run.ticks
    # Ended by the meter (the cube pushed, then still), not by the 200-tick limit ...
    assert PUSH_REST_TICKS < run.ticks < TASKS["push"].clip_ticks
    # ... and not at success: the clip kept going once the cube was on target.
    first = success.index(True)
    assert first < run.ticks - PUSH_REST_TICKS
    assert run.outcome.final_distance is not None
    assert run.outcome.final_distance < PUSH_SUCCESS_DISTANCE


def test_the_worker_rate_films_every_second_tick_and_the_last(
    worker: ClipRenderer, wipe_env: WipeEnv
) -> None:
    assert worker.tick_stride() == 2
    for ticks in (7, 8):  # an odd clip still ends on its last tick
        clip, run = film(worker, wipe_env, 0.81, 0.8, seed=0, max_ticks=ticks)
        assert run.ticks == ticks and clip.n_frames == 1 + (ticks + 1) // 2


def test_bad_input(wipe_env: WipeEnv) -> None:
    with pytest.raises(ValueError, match="candidate=nan must be finite"):
        run_preference_clip(wipe_env, EXPERT, 0.81, float("nan"), 0)
    with pytest.raises(ValueError, match="true_phi=inf must be finite"):
        run_preference_clip(wipe_env, EXPERT, float("inf"), 0.81, 0)
    for bad in (0, -1, True, 2.0):
        with pytest.raises(ValueError, match=f"max_ticks={bad!r} must be an int >= 1"):
            run_preference_clip(wipe_env, EXPERT, 0.81, 0.81, 0, max_ticks=bad)  # type: ignore[arg-type]
