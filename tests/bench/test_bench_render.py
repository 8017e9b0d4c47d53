"""The render benchmark writes its JSON keys (timings are for `make bench`, not asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.render import clip_cpu_ms
from bench.render_clips import benchmark_render
from coachlab.cli import main
from core.tasks.wipe import WIPE_CLIP_TICKS

SIZE_KEYS = {"renderer_open_s", "render_fps", "encode_fps", "clip_3s_s"}
QUERY_KEYS = {"feedback_step_s", "feedback_step_ticks", "preference_2_s", "preference_2_frames"}


def test_bench_render_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    args = ["bench", "render", "--out", str(out), "--repeats", "1", "--clip-repeats", "1"]
    assert main(args) == 0
    result = json.loads(out.read_text())
    assert set(result) == {
        "machine",
        "repeats",
        "clip_seconds",
        "fps",
        "sim_3s_s",
        "sizes",
        "clip_cpu_ms",
    }
    assert set(result["machine"]) == {"platform", "python", "cpus", "mujoco_gl"}
    assert (result["repeats"], result["clip_seconds"], result["fps"]) == (1, 3.0, 20)
    assert result["sim_3s_s"] > 0
    small, large = result["sizes"]["320x240"], result["sizes"]["640x480"]
    assert set(small) == SIZE_KEYS | QUERY_KEYS and set(large) == SIZE_KEYS
    assert all(small[k] > 0 for k in SIZE_KEYS | {"feedback_step_s", "preference_2_s"})
    assert all(large[k] > 0 for k in SIZE_KEYS)
    # One 4x4 cell slid (a step of ~10-25 ticks); two wipe clips of the task table's
    # length at 20 fps: the start frame and one a tick.
    assert 5 <= small["feedback_step_ticks"] < 60
    assert small["preference_2_frames"] == [WIPE_CLIP_TICKS + 1] * 2
    cpu = result["clip_cpu_ms"]
    assert set(cpu) == {
        "size",
        "controller",
        "push_controller",
        "preference_clip_ms",
        "push_clip_ms",
        "feedback_branch_ms",
    }
    assert cpu["size"] == [320, 240] and isinstance(cpu["controller"], str)
    assert isinstance(cpu["push_controller"], str)
    for k in ("preference_clip_ms", "push_clip_ms", "feedback_branch_ms"):
        assert set(cpu[k]) == {"median", "min"} and cpu[k]["median"] >= cpu[k]["min"] > 0


def test_bench_render_refuses_no_repeats() -> None:
    with pytest.raises(ValueError, match="repeats=0"):
        benchmark_render(repeats=0)
    with pytest.raises(ValueError, match="repeats=0"):
        clip_cpu_ms(repeats=0)
