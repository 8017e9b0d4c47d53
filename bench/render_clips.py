"""Rendering benchmark: what a clip costs, split into sim, render and encode.

`benchmark_render()` times, per frame size: opening a renderer; rendering alone
(frames/s, a moving arm, decorations included); encoding alone; a 3 s wipe clip end
to end (sim + render + encode, one frame per 20 Hz tick); and at the default size
a feedback-step clip (one 4x4 grid move) and a 2-clip preference query. Figures are
medians over `repeats`, with the renderer kept warm as a worker keeps it.
"""

from __future__ import annotations

import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from core.planner.grid import GridSpec
from core.policy.controller import ExpertController
from core.render.clips import (
    bind_phi,
    controller_act,
    render_feedback_step,
    render_preference_clips,
    reset_to,
)
from core.render.decor import GridDecor
from core.render.renderer import ClipRenderer
from core.sim.envs import WipeEnv

CLIP_SECONDS = 3.0
TICK_HZ = 20


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def benchmark_render(
    repeats: int = 3,
    sizes: Sequence[tuple[int, int]] = ((320, 240), (640, 480)),
    clip_dir: Path | str | None = None,
) -> dict[str, Any]:
    """Time clip rendering on this machine; returns a JSON-ready dict (seconds, fps)."""
    if repeats < 1:
        raise ValueError(f"repeats={repeats} must be >= 1")
    with tempfile.TemporaryDirectory(prefix="coachlab-render-bench-") as tmp:
        out_dir = Path(clip_dir) if clip_dir is not None else Path(tmp)
        return _run(repeats, sizes, out_dir)


class _Bench:
    """One warm env, a 4x4 grid and the expert: the same work a render worker does."""

    def __init__(self, repeats: int) -> None:
        self.repeats = repeats
        self.expert = ExpertController()
        self.act = controller_act(self.expert)
        self.env = WipeEnv(max_steps=10**6)
        self.spec = GridSpec.for_desk(4, 4)
        self.ticks = int(CLIP_SECONDS * TICK_HZ)
        self.start = self.spec.cell_center(0, 0)
        goal = self.spec.cell_center(3, 3)
        self.reset = reset_to(self.env, seed=0, options={"start": self.start, "goal": goal})
        self.decor = GridDecor(self.spec, frozenset({(0, 0)}), (0, 0), (1, 0))

    def sim_only(self) -> float:
        def run() -> None:
            _, obs = self.reset()
            for _ in range(self.ticks):
                obs, *_ = self.env.step(self.expert.action(self.env, obs, 0.81))

        return _median_time(run, self.repeats)

    def size(self, renderer: ClipRenderer, with_queries: bool) -> dict[str, Any]:
        env = self.env
        row: dict[str, Any] = {}
        t = time.perf_counter()
        renderer.renderer_for(env.scene.model)
        row["renderer_open_s"] = time.perf_counter() - t
        # Render alone: replay the states of a moving trajectory.
        _, obs = self.reset()
        states = []
        for _ in range(self.ticks):
            obs, *_ = env.step(self.expert.action(env, obs, 0.81))
            states.append(env.scene.q.copy())
        frames: list[np.ndarray] = []

        def render_all() -> None:
            frames.clear()
            for q in states:
                env.scene.set_arm_state(q, np.zeros(6))
                frames.append(
                    renderer.frame(env.scene, force=10.0, nominal_force=10.0, grid=self.decor)
                )

        row["render_fps"] = self.ticks / _median_time(render_all, self.repeats)
        row["encode_fps"] = self.ticks / _median_time(
            lambda: renderer.write_clip(frames), self.repeats
        )

        def clip_3s() -> None:
            _, obs = self.reset()
            with renderer.writer() as w:
                w.append(renderer.frame(env.scene, grid=self.decor))
                for _ in range(self.ticks - 1):
                    obs, _, _, _, info = env.step(self.expert.action(env, obs, 0.81))
                    w.append(
                        renderer.frame(env.scene, force=info["contact_force"], grid=self.decor)
                    )
                w.finish()

        row["clip_3s_s"] = _median_time(clip_3s, self.repeats)
        if with_queries:
            step_ticks: list[int] = []
            start_reset = reset_to(env, 0, {"start": self.start, "goal": self.start})

            def feedback() -> None:
                _, obs = start_reset()
                res = render_feedback_step(
                    renderer,
                    env,
                    obs,
                    self.spec,
                    {(0, 0)},
                    (0, 0),
                    (1, 0),
                    bind_phi(self.act, 0.81),
                )
                step_ticks.append(res.outcome.ticks)

            row["feedback_step_s"] = _median_time(feedback, self.repeats)
            row["feedback_step_ticks"] = step_ticks[-1]
            pref_frames: list[int] = []

            def preference() -> None:
                clips = render_preference_clips(renderer, self.reset, [0.78, 0.81], self.act)
                pref_frames[:] = [c.clip.n_frames for c in clips]

            row["preference_2_s"] = _median_time(preference, self.repeats)
            row["preference_2_frames"] = pref_frames
        return row


def _run(repeats: int, sizes: Sequence[tuple[int, int]], clip_dir: Path) -> dict[str, Any]:
    bench = _Bench(repeats)
    result: dict[str, Any] = {
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "mujoco_gl": os.environ.get("MUJOCO_GL"),
        },
        "repeats": repeats,
        "clip_seconds": CLIP_SECONDS,
        "fps": TICK_HZ,
        "sim_3s_s": bench.sim_only(),
        "sizes": {},
    }
    for width, height in sizes:
        with ClipRenderer(clip_dir, width, height) as renderer:
            row = bench.size(renderer, with_queries=(width, height) == (320, 240))
        result["sizes"][f"{width}x{height}"] = row
    bench.env.close()
    return result


if __name__ == "__main__":  # pragma: no cover - ad-hoc use; the CLI wires the real command
    import json

    os.environ.setdefault("MUJOCO_GL", "egl")
    print(json.dumps(benchmark_render(), indent=2))
