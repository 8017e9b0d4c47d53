"""Feedback clips: one planner step of π_abstract, executed on the desk and filmed.

`film_planner_step` replaced the builder that drove the sponge to a target cell from a
caller-positioned env: the step is now `AbstractEnv.step` itself (the grid world, the
arrival check and the resync on a miss included), with a camera on its tick hook.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from core.clips import StepCamera, film_planner_step, restore, snapshot, wiped_cells
from core.clips.feedback import HOLD_S, WALL_BUMP_S
from core.envs import WipeEnv
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import GridSpec, Move
from core.policy.controller import ExpertController
from core.render.decor import GridDecor
from core.render.filmer import as_mp4
from core.render.renderer import ClipRenderer
from tests.clips.video import changed_fraction, decoded_frames


@pytest.fixture(scope="module")
def aenv() -> Iterator[AbstractEnv]:
    """A 4x4 grid starting on (0, 1), the expert driving, the true desk height believed."""
    env = AbstractEnv(ExpertController(), AbstractEnvConfig(rows=4, cols=4, start=(0, 1)))
    yield env
    env.close()


def test_wiped_cells_reads_the_bitmask() -> None:
    spec = GridSpec.for_desk(3, 4)
    mask = 1 << spec.index(0, 0) | 1 << spec.index(1, 2) | 1 << spec.index(2, 3)
    assert wiped_cells(spec, mask) == [(0, 0), (1, 2), (2, 3)]
    assert wiped_cells(spec, 0) == []


def test_a_step_moves_the_arm_to_the_planned_cell(
    renderer: ClipRenderer, aenv: AbstractEnv
) -> None:
    aenv.reset(seed=0)
    assert aenv.step(Move.UP).transition.cell == (1, 1)
    filmed = film_planner_step(aenv, Move.UP, renderer)
    step = filmed.step
    assert (filmed.before_cell, sorted(filmed.before_wiped)) == ((1, 1), [(0, 1), (1, 1)])
    assert step.arrived and step.goal_cell == step.transition.cell == (2, 1)
    assert not step.transition.wall_bump and step.transition.entered_unwiped
    assert 5 <= step.ticks < aenv.config.max_ticks_per_step
    assert 1.0 < step.mean_contact_force < 60.0 and step.in_band_fraction > 0.5
    # 20 fps: the start, one frame per tick (the last included), then HOLD_S held.
    hold = round(HOLD_S * renderer.fps)
    assert hold == 6
    assert filmed.clip.n_frames == 1 + step.ticks + hold
    # The controller was handed the target cell's centre as its goal g.
    np.testing.assert_allclose(aenv.obs[WipeEnv.OBS["goal"]], aenv.spec.cell_center(2, 1))
    frames = decoded_frames(as_mp4(filmed.clip).path)
    assert len(frames) == filmed.clip.n_frames
    # The arm moves: the last frame differs from the first well beyond codec noise ...
    assert changed_fraction(frames[-1], frames[0]) > 0.005
    # ... and the held frames at the end do not.
    assert all(changed_fraction(f, frames[-1]) < 0.001 for f in frames[-hold:])


def test_the_worker_rate_films_every_second_tick_and_holds(
    worker: ClipRenderer, aenv: AbstractEnv
) -> None:
    aenv.reset(seed=0)
    filmed = film_planner_step(aenv, Move.LEFT, worker)
    ticks = filmed.step.ticks
    # 10 fps: the start, every second tick and the last, then 0.3 s (3 frames) held.
    assert ticks > 2 and filmed.clip.n_frames == 1 + (ticks + 1) // 2 + 3


@pytest.mark.parametrize(("fps_renderer", "frames"), [("renderer", 10), ("worker", 5)])
def test_a_wall_bump_is_half_a_second_of_a_still_arm(
    fps_renderer: str, frames: int, aenv: AbstractEnv, request: pytest.FixtureRequest
) -> None:
    r: ClipRenderer = request.getfixturevalue(fps_renderer)
    aenv.reset(seed=0)
    before = aenv.tool_xy
    filmed = film_planner_step(aenv, Move.DOWN, r)  # row 0: DOWN leaves the grid
    step = filmed.step
    assert step.transition.wall_bump and step.ticks == 0 and aenv.tool_xy == before
    assert filmed.clip.n_frames == frames and filmed.clip.duration_s == WALL_BUMP_S
    decoded = decoded_frames(as_mp4(filmed.clip).path)
    # x264 refines a still picture over its frames; the force bar's labels have the
    # sharpest edges, ~0.1 % of the pixels. A moving arm changes several times that.
    assert all(changed_fraction(f, decoded[0]) < 0.002 for f in decoded)


def test_cells_are_tinted_as_the_sponge_wipes_them(
    renderer: ClipRenderer, aenv: AbstractEnv
) -> None:
    aenv.reset(seed=0)
    spec, world = aenv.spec, aenv.world
    decor = GridDecor(spec, frozenset(wiped_cells(spec, world.wiped)), world.cell, (1, 1))
    with renderer.writer() as writer:
        cam = StepCamera(renderer, writer, decor, spec)
        cam.film(aenv.env)
        with pytest.raises(ValueError, match="nothing filmed yet"):
            StepCamera(renderer, writer, decor, spec).hold(1)
        step = aenv.step(Move.UP, on_tick=cam)
        writer.finish()
    assert decor.wiped == {(0, 1)}
    # The cell the sponge slid into while pressing is tinted by the end of the step,
    # the same cells the grid world counts as wiped.
    assert step.arrived and cam.decor.wiped == {(0, 1), (1, 1)}
    assert cam.decor.wiped == set(wiped_cells(spec, world.wiped))
    assert (cam.decor.current, cam.decor.target) == ((0, 1), (1, 1))


def test_refilming_a_restored_step_repeats_it(worker: ClipRenderer, aenv: AbstractEnv) -> None:
    aenv.reset(seed=0)
    state = snapshot(aenv)
    # Both from the restored state, as a render worker films every branch (`restore`
    # recomputes MuJoCo's derived quantities with mj_forward, which after a live mj_step
    # still describe the previous substep, so a live continuation differs by ~1e-4 N in
    # the contact force). The second restore follows a step that moved the goal marker:
    # the first frame must still show the snapshot's goal, not the last branch's.
    restore(aenv, state)
    a = film_planner_step(aenv, Move.UP, worker)
    restore(aenv, state)
    b = film_planner_step(aenv, Move.UP, worker)
    # (step_index counts the live env's steps, which a snapshot does not carry)
    drop = {"step_index"}
    assert {k: v for k, v in a.step.to_row().items() if k not in drop} == {
        k: v for k, v in b.step.to_row().items() if k not in drop
    }
    assert (a.before_cell, a.before_wiped) == (b.before_cell, b.before_wiped)
    # The same frames: the same poster and, from the worker's single-threaded encoder
    # (multi-threaded x264 need not give the same bytes twice), the same content name.
    assert as_mp4(a.clip).poster_png == as_mp4(b.clip).poster_png
    assert a.clip.n_frames == b.clip.n_frames and a.clip.key == b.clip.key
