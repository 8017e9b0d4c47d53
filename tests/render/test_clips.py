"""Clip builders: a filmed feedback step and N preference clips of one start state."""

from __future__ import annotations

import imageio_ffmpeg
import numpy as np
import pytest

from bench.render_clips import benchmark_render
from core.planner.grid import GridSpec
from core.policy.controller import ExpertController
from core.render.clips import (
    DEFAULT_HOLD_FRAMES,
    bind_phi,
    controller_act,
    render_feedback_step,
    render_preference_clips,
    reset_to,
)
from core.render.renderer import ClipRenderer
from core.sim.envs import PushEnv, WipeEnv

ACT = controller_act(ExpertController())


def decoded_frames(path: object) -> list[np.ndarray]:
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]


def test_feedback_step_moves_the_arm_to_the_planned_cell(
    renderer: ClipRenderer, wipe_env: WipeEnv, grid: GridSpec
) -> None:
    start = grid.cell_center(1, 1)
    _, obs = reset_to(wipe_env, 0, {"start": start, "goal": start})()
    res = render_feedback_step(
        renderer, wipe_env, obs, grid, {(0, 1), (1, 1)}, (1, 1), (2, 1), bind_phi(ACT, 0.81)
    )
    out = res.outcome
    assert out.reached and out.cell == out.target == (2, 1)
    assert 5 <= out.ticks < 60 and len(out.contact_forces) == out.ticks
    assert 1.0 < out.mean_contact_force < 60.0 and out.in_band_fraction > 0.5
    assert res.clip.n_frames == out.ticks + 1 + DEFAULT_HOLD_FRAMES
    assert np.allclose(res.obs[WipeEnv.OBS["goal"]], grid.cell_center(2, 1))
    frames = decoded_frames(res.clip.path)
    assert len(frames) == res.clip.n_frames
    # The arm moves: the last frame differs from the first well beyond codec noise.
    moved = np.abs(frames[-1].astype(int) - frames[0].astype(int)).sum(axis=2) > 60
    assert moved.mean() > 0.005


def test_feedback_step_reuses_a_spec_keyed_clip(
    renderer: ClipRenderer, wipe_env: WipeEnv, grid: GridSpec
) -> None:
    start = grid.cell_center(0, 0)
    reset = reset_to(wipe_env, 0, {"start": start, "goal": start})
    spec = {"session": "s1", "step": 0}
    a = render_feedback_step(
        renderer,
        wipe_env,
        reset()[1],
        grid,
        set(),
        (0, 0),
        (0, 1),
        bind_phi(ACT, 0.81),
        spec_key=spec,
    )
    b = render_feedback_step(
        renderer,
        wipe_env,
        reset()[1],
        grid,
        set(),
        (0, 0),
        (0, 1),
        bind_phi(ACT, 0.81),
        spec_key=spec,
    )
    assert not a.clip.cached and b.clip.cached and a.clip.path == b.clip.path
    assert a.outcome == b.outcome
    with pytest.raises(ValueError, match="max_ticks=0"):
        render_feedback_step(
            renderer,
            wipe_env,
            reset()[1],
            grid,
            set(),
            (0, 0),
            (0, 1),
            bind_phi(ACT, 0.81),
            max_ticks=0,
        )


def test_wipe_preference_clips_share_a_start_state(
    renderer: ClipRenderer, wipe_env: WipeEnv
) -> None:
    reset = reset_to(wipe_env, 3, {"start": (0.40, -0.1), "goal": (0.55, 0.1)})
    clips = render_preference_clips(renderer, reset, [0.76, 0.81], ACT, ticks=20)
    assert [c.summary.phi for c in clips] == [0.76, 0.81]
    # The rendered first frames (the posters) are identical; decoded, they differ only
    # by x264's rate control, which looks ahead at the frames that follow.
    assert clips[0].clip.poster_png == clips[1].clip.poster_png
    first = [decoded_frames(c.clip.path)[0].astype(int) for c in clips]
    assert np.abs(first[0] - first[1]).mean() < 2.0
    assert clips[0].clip.path != clips[1].clip.path
    wrong, right = (c.summary for c in clips)
    assert right.in_band_fraction is not None and wrong.in_band_fraction is not None
    assert right.mean_contact_force is not None and wrong.mean_contact_force is not None
    # Believing the desk 5 cm low, the expert presses far too hard.
    assert wrong.mean_contact_force > right.mean_contact_force
    assert right.to_outcome().score > wrong.to_outcome().score


def test_push_preference_clips_report_the_cube_distance(renderer: ClipRenderer) -> None:
    env = PushEnv()
    try:
        clips = render_preference_clips(renderer, reset_to(env, 1), [0.2, 2.0], ACT, ticks=8)
    finally:
        renderer.release(env.scene.model)
        env.close()
    for c in clips:
        assert c.summary.task == "push" and c.summary.final_distance is not None
        assert c.summary.to_outcome().final_distance == c.summary.final_distance
        assert c.clip.n_frames == c.summary.ticks + 1


def test_preference_bad_input(renderer: ClipRenderer, wipe_env: WipeEnv) -> None:
    reset = reset_to(wipe_env, 0)
    with pytest.raises(ValueError, match=r"N=1: \[0.81\]"):
        render_preference_clips(renderer, reset, [0.81], ACT)
    with pytest.raises(ValueError, match="finite"):
        render_preference_clips(renderer, reset, [0.81, float("nan")], ACT)
    with pytest.raises(ValueError, match="ticks=0"):
        render_preference_clips(renderer, reset, [0.78, 0.81], ACT, ticks=0)
    seeds = iter([0, 1])

    def drifting_reset() -> tuple[WipeEnv, np.ndarray]:
        obs, _ = wipe_env.reset(seed=next(seeds))
        return wipe_env, obs

    with pytest.raises(ValueError, match="different start state"):
        render_preference_clips(renderer, drifting_reset, [0.78, 0.81], ACT, ticks=1)


def test_benchmark_reports_timings() -> None:
    result = benchmark_render(repeats=1, sizes=((160, 120),))
    row = result["sizes"]["160x120"]
    assert set(row) >= {"renderer_open_s", "render_fps", "encode_fps", "clip_3s_s"}
    assert all(v > 0 for v in row.values())
    with pytest.raises(ValueError, match="repeats=0"):
        benchmark_render(repeats=0)
