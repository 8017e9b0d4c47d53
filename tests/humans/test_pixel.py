"""The pixel teacher reads real clips of the server's pipeline (MuJoCo, EGL, x264, PyAV)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from core.clips import FeedbackGrid, FeedbackSimulator, PreferenceSimulator, worker_renderer
from core.humans.feedback import ScriptedFeedbackTeacher
from core.humans.outcomes import StepOutcome
from core.humans.pixel import (
    PixelTeacher,
    decode_frames,
    find_force_bar,
    find_inset,
    is_pixel,
    read_push,
    read_step,
    read_wipe,
)
from core.humans.preference import BPrefTeacher, ScriptedPreferenceTeacher
from core.policy.controller import ExpertController
from core.render.filmer import mp4_bytes
from core.tasks.wipe import WIPE_NOMINAL_FORCE
from core.types import Task

SEED = 11
"""A clip seed the pixel teacher was not tuned on (its thresholds: clip seed 3)."""


@pytest.fixture(scope="module")
def films(tmp_path_factory: pytest.TempPathFactory) -> Iterator[PreferenceSimulator]:
    with worker_renderer(tmp_path_factory.mktemp("clips"), 320, 240) as renderer:
        yield PreferenceSimulator(renderer, lambda _task: ExpertController())


def mp4(films: PreferenceSimulator, task: Task, truth: float, candidate: float) -> bytes:
    return mp4_bytes(films.film(task, truth, candidate, SEED).clip)


def test_wipe_reads_the_force_bar_like_the_hidden_outcome(films: PreferenceSimulator) -> None:
    run = films.film("wipe", 0.80, 0.79, SEED)
    frames = decode_frames(mp4_bytes(run.clip))
    bar = find_force_bar(frames)
    assert bar.aim == pytest.approx(WIPE_NOMINAL_FORCE, abs=0.5)  # read off the aim mark
    seen = read_wipe(frames)
    hidden = run.run.outcome
    assert seen.contact_in_band_fraction is not None and hidden.contact_in_band_fraction
    # Over the second half the sponge is in band throughout, as the simulation says.
    assert seen.contact_in_band_fraction == 1.0 and hidden.contact_in_band_fraction > 0.6


def test_wipe_prefers_the_candidate_closest_to_the_truth(films: PreferenceSimulator) -> None:
    judge = PixelTeacher("wipe")
    query = {"kind": "preference", "clips": [{}, {}, {}]}
    # Too low (presses hard), the truth's neighbour, too high (hovers, never touches).
    clips = [mp4(films, "wipe", 0.803, c) for c in (0.77, 0.80, 0.84)]
    scores = [o.score for o in judge.outcomes(clips)]
    assert scores[1] > scores[0] and scores[1] > scores[2]
    assert judge.prefer(query, clips, np.random.default_rng(0)).choice == 1
    # Two clips that never touch: the one hovering lower is closer.
    high = [mp4(films, "wipe", 0.78, c) for c in (0.82, 0.86)]
    low, higher = judge.outcomes(high)
    assert low.contact_in_band_fraction == higher.contact_in_band_fraction == 0.0
    assert low.score > higher.score


def test_push_reads_where_the_cube_stops(films: PreferenceSimulator) -> None:
    short = films.film("push", 0.6, 0.2, SEED)  # believes it light: stops short
    right = films.film("push", 0.6, 0.6, SEED)
    seen_short, seen_right = (read_push(decode_frames(mp4_bytes(f.clip))) for f in (short, right))
    for seen, f in ((seen_short, short), (seen_right, right)):
        assert seen.final_distance == pytest.approx(f.run.outcome.final_distance, abs=0.006)
    assert seen_short.final_overshoot is not None and seen_short.final_overshoot < -0.005
    assert seen_right.score > seen_short.score


def test_feedback_steps_from_the_clip_and_the_grid_view(tmp_path: Path) -> None:
    with worker_renderer(tmp_path, 320, 240) as renderer:
        sim = FeedbackSimulator(renderer, ExpertController())
        grid = FeedbackGrid(3, 3, 9)
        state = sim.initial_state(grid, 0)
        seen = []
        for move in range(4):  # from the corner: two slide, two bump a wall
            branch = sim.render_branch(grid, state, move)
            view = {
                "rows": 3,
                "cols": 3,
                "move": branch.row["move_name"],
                "step_index": 0,
                "before": branch.row["before"],
            }
            step = read_step(decode_frames(mp4_bytes(branch.clip)), view)
            hidden = StepOutcome(
                bool(branch.row["entered_unwiped"]),
                bool(branch.row["revisit"]),
                bool(branch.row["wall_bump"]),
                0,
            )
            assert step == hidden
            seen.append(step.wall_bump)
    assert sorted(seen) == [False, False, True, True]


def test_clips_carry_an_inset_and_the_labelled_bar(films: PreferenceSimulator) -> None:
    frames = decode_frames(mp4(films, "push", 0.5, 0.5))
    box = find_inset(frames)
    assert box is not None and box.x0 < 10 and 80 < box.x1 - box.x0 < 160
    assert find_force_bar(frames).aim is None  # push has no nominal press


def test_specs() -> None:
    assert is_pixel("pixel") and is_pixel("pixel:0.2") and not is_pixel("perfect")
    assert PixelTeacher("wipe").preference == ScriptedPreferenceTeacher()
    assert PixelTeacher("push", "pixel:0.2").preference == ScriptedPreferenceTeacher(0.2)
    assert PixelTeacher("push", "pixel:0.2").feedback_teacher == ScriptedFeedbackTeacher(0.2)
    bpref = PixelTeacher("wipe", "pixel:bpref:beta=2,eps=0.1").preference
    assert bpref == BPrefTeacher(beta=2.0, mistake_rate=0.1)
    with pytest.raises(ValueError, match="answers from the truth"):
        PixelTeacher("wipe", "pixel:perfect")
    with pytest.raises(ValueError, match="starts with 'pixel'"):
        PixelTeacher("wipe", "visible")
    with pytest.raises(ValueError, match="not a playable MP4"):
        decode_frames(b"not an mp4")


def test_a_mistake_rate_of_one_always_picks_the_worse_clip(films: PreferenceSimulator) -> None:
    clips = [mp4(films, "wipe", 0.81, c) for c in (0.76, 0.81)]
    query = {"kind": "preference", "clips": [{}, {}]}
    right = PixelTeacher("wipe").prefer(query, clips, np.random.default_rng(0))
    wrong = PixelTeacher("wipe", "pixel:1.0").prefer(query, clips, np.random.default_rng(0))
    assert right.choice == 1 and wrong.choice == 0
    with pytest.raises(ValueError, match="shows 2 clips, got 1"):
        PixelTeacher("wipe").prefer(query, clips[:1], np.random.default_rng(0))
