"""State clips: the wire format round-trips, records what the scene was, refuses hostile
bytes, stays small, and replays through EGL as the same pixels as filming directly."""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
import pytest

from core.clips.feedback import film_planner_step
from core.clips.filming import PreferenceCamera
from core.clips.preference import run_preference_clip
from core.clips.snapshot import restore, snapshot
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import Move
from core.policy.controller import ExpertController
from core.render.encode import ClipWriter, Frame
from core.render.manifest import task_manifest, weld_roots
from core.render.renderer import ClipRenderer
from core.render.state_clip import (
    MAGIC,
    StateClip,
    StateRecorder,
    decode_state_clip,
)
from core.render.state_video import StatePoser, state_frames
from core.tasks import candidates_for, make_env


class _KeepingWriter(ClipWriter):
    def __init__(self, kept: list[Frame], *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.kept = kept

    def append(self, frame: Frame) -> None:
        self.kept.append(frame.copy())
        super().append(frame)


class KeepingRenderer(ClipRenderer):
    """A ClipRenderer that also keeps every frame its clips are written with."""

    kept: list[Frame]

    def writer(self, spec_key: Any = None, poster_index: int = 0) -> ClipWriter:
        self.kept = []
        return _KeepingWriter(
            self.kept, self.clip_dir, self.width, self.height, self.fps, poster_index=poster_index
        )


def _preference_clip(task: str, ticks: int | None = None) -> tuple[StateClip, list[np.ndarray]]:
    """A state clip of the expert believing a wrong φ, and each frame's world poses."""
    env = make_env(task)
    values = candidates_for(task).values
    rec = StateRecorder()
    poses: list[np.ndarray] = []

    def hook(env_: object, info: object, last: bool) -> None:
        camera(env_, info, last)  # type: ignore[arg-type]
        d = env.scene.data
        poses.append(np.concatenate([d.xpos, d.xquat], axis=1).copy())

    with rec.writer() as w:
        camera = PreferenceCamera(rec, w)
        run_preference_clip(
            env, ExpertController(), float(values[2]), float(values[5]), 3, on_tick=hook,
            max_ticks=ticks,
        )  # fmt: skip
        clip = w.finish()
    assert isinstance(clip, StateClip)
    return clip, poses


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_a_clip_round_trips_and_holds_each_ticks_poses(task: str) -> None:
    clip, poses = _preference_clip(task, ticks=20)
    d = decode_state_clip(clip.data)
    h = d.header
    assert h["task"] == task and h["fps"] == 20 and h["frames"] == clip.n_frames == len(poses)
    assert h["manifest"] == task_manifest(task)[0]
    roots = weld_roots(make_env(task).scene.model)
    assert h["bodies"] == roots
    for k in range(clip.n_frames):
        np.testing.assert_allclose(d.poses[k], poses[k][roots].astype(np.float32), atol=0)
    assert np.isfinite(d.force).all() and (d.wiped == 0).all()


def test_a_three_second_clip_is_under_16_kb() -> None:
    clip, _ = _preference_clip("wipe", ticks=60)
    assert clip.n_frames == 61 and clip.size <= 16 * 1024, clip.size


def test_a_world_puts_its_desk_and_markers_in_the_header() -> None:
    clip, _ = _preference_clip("wipe", ticks=5)
    h = decode_state_clip(clip.data).header
    desk = make_env("wipe").scene.desk_geom
    # The desk top at this world's height (φ = the second candidate).
    top = h["overrides"]["geom"][str(desk)][2] + 0.025
    assert top == pytest.approx(h["desk_height"], abs=1e-6)
    assert h["desk_height"] == pytest.approx(float(candidates_for("wipe").values[2]))


def test_a_marker_moved_during_a_step_is_recorded_where_it_moves() -> None:
    aenv = AbstractEnv(ExpertController(), AbstractEnvConfig(rows=3, cols=3, max_steps=10))
    aenv.reset(seed=1)
    filmed = film_planner_step(aenv, Move(0), StateRecorder())
    assert isinstance(filmed.clip, StateClip)
    h = decode_state_clip(filmed.clip.data).header
    assert h["grid"]["rows"] == 3 and h["camera"] == "desk"
    (frame, moved), *_ = h["override_changes"]
    goal = str(aenv.env.scene.goal_site)
    assert frame >= 1 and moved["site"][goal] != h["overrides"]["site"].get(goal)


def _hostile(data: bytes) -> list[bytes]:
    (h,) = struct.unpack("<I", data[4:8])
    header = json.loads(data[8 : 8 + h])
    big = json.dumps({**header, "frames": 10**6}).encode()
    big += b" " * (-len(big) % 4)
    return [
        b"",
        b"CLST",
        b"NOPE" + data[4:],
        data[:-4],
        data + b"\0\0\0\0",
        MAGIC + struct.pack("<I", 2**31) + data[8:],
        MAGIC + struct.pack("<I", 4) + b"{]  " + data[8 + h :],
        MAGIC + struct.pack("<I", len(big)) + big + data[8 + h :],
    ]


def test_hostile_bytes_get_a_value_error_saying_why() -> None:
    clip, _ = _preference_clip("push", ticks=5)
    for bad in _hostile(clip.data):
        with pytest.raises(ValueError, match="state clip"):
            decode_state_clip(bad)


def test_egl_draws_a_state_clip_as_it_draws_the_scene_itself(tmp_path: object) -> None:
    """Filming directly and replaying the clip's poses give the same pixels (float32
    rounding aside), decorations, inset and moved markers included."""
    aenv = AbstractEnv(ExpertController(), AbstractEnvConfig(rows=3, cols=3, max_steps=10))
    aenv.reset(seed=1)
    start = snapshot(aenv)
    state = film_planner_step(aenv, Move(0), StateRecorder()).clip
    assert isinstance(state, StateClip)
    restore(aenv, start)
    renderer = KeepingRenderer(str(tmp_path), fps=20)
    film_planner_step(aenv, Move(0), renderer)
    direct = renderer.kept
    replayed = list(state_frames(state.data, renderer, StatePoser("wipe")))
    assert len(replayed) == len(direct) == state.n_frames
    worst = max(
        float(np.abs(a.astype(int) - b.astype(int)).mean())
        for a, b in zip(direct, replayed, strict=True)
    )
    assert worst < 0.01, worst
    renderer.close()
