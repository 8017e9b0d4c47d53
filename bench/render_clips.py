"""Rendering benchmark: what a clip costs, split into sim, render and encode.

`benchmark_render()` times, per frame size: opening a renderer; rendering alone
(frames/s, a moving arm, decorations included); encoding alone; a 3 s wipe clip end
to end (sim + render + encode, one frame per 20 Hz tick); and at the default size
a feedback-step clip (one 4x4 grid move, `film_planner_step`) and a 2-clip preference
query (`preference_query`: `run_preference_clip` filmed by a `PreferenceCamera`).
Figures are medians over `repeats`, with the renderer kept warm as a worker keeps it.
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

from core.clips import (
    PreferenceCamera,
    PreferenceRun,
    film_planner_step,
    restore,
    run_preference_clip,
    snapshot,
)
from core.envs import TaskEnv, WipeEnv
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import GridSpec, Move
from core.policy.controller import ExpertController, LowLevelController
from core.render.decor import GridDecor
from core.render.encode import Clip
from core.render.renderer import ClipRenderer
from core.types import FloatArray

CLIP_SECONDS = 3.0
TICK_HZ = 20
TRUE_PHI = 0.81
"""The benchmark's desk height (the default)."""
PREFERENCE_CANDIDATES = (0.78, 0.81)
"""The φ_i of the timed 2-clip preference query."""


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


def preference_query(
    renderer: ClipRenderer,
    env: TaskEnv,
    controller: LowLevelController,
    true_phi: float,
    candidates: Sequence[float],
    seed: int,
    max_ticks: int | None = None,
) -> list[tuple[Clip, PreferenceRun]]:
    """One filmed clip per candidate φ_i, all from the seeded start: the clip pipeline's
    `run_preference_clip` with a `PreferenceCamera` on, as a render worker films them."""
    out = []
    for phi in candidates:
        with renderer.writer() as writer:
            run = run_preference_clip(
                env,
                controller,
                true_phi,
                phi,
                seed,
                on_tick=PreferenceCamera(renderer, writer),
                max_ticks=max_ticks,
            )
            out.append((writer.finish(), run))
    return out


class _Bench:
    """One warm env, a 4x4 grid and the expert: the same work a render worker does."""

    def __init__(self, repeats: int) -> None:
        self.repeats = repeats
        self.expert = ExpertController()
        self.env = WipeEnv(max_steps=10**6)
        self.spec = GridSpec.for_desk(4, 4)
        self.ticks = int(CLIP_SECONDS * TICK_HZ)
        self.start = self.spec.cell_center(0, 0)
        self.goal = self.spec.cell_center(3, 3)
        self.decor = GridDecor(self.spec, frozenset({(0, 0)}), (0, 0), (1, 0))
        # The feedback step: the grid world on the same env, reset once; each timed step
        # restores that state, as a worker restores a session's snapshot.
        self.aenv = AbstractEnv(self.expert, AbstractEnvConfig(rows=4, cols=4), env=self.env)
        self.aenv.reset(seed=0)
        self.step_state = snapshot(self.aenv)

    def reset(self) -> FloatArray:
        """The env at a fixed start, sliding from the first cell towards the far corner."""
        obs, _ = self.env.reset(seed=0, options={"start": self.start, "goal": self.goal})
        return obs

    def sim_only(self) -> float:
        def run() -> None:
            obs = self.reset()
            for _ in range(self.ticks):
                obs, *_ = self.env.step(self.expert.action(self.env, obs, TRUE_PHI))

        return _median_time(run, self.repeats)

    def size(self, renderer: ClipRenderer, with_queries: bool) -> dict[str, Any]:
        env = self.env
        row: dict[str, Any] = {}
        t = time.perf_counter()
        renderer.renderer_for(env.scene.model)
        row["renderer_open_s"] = time.perf_counter() - t
        # Render alone: replay the states of a moving trajectory.
        obs = self.reset()
        states = []
        for _ in range(self.ticks):
            obs, *_ = env.step(self.expert.action(env, obs, TRUE_PHI))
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
            obs = self.reset()
            with renderer.writer() as w:
                w.append(renderer.frame(env.scene, grid=self.decor))
                for _ in range(self.ticks - 1):
                    obs, _, _, _, info = env.step(self.expert.action(env, obs, TRUE_PHI))
                    w.append(
                        renderer.frame(env.scene, force=info["contact_force"], grid=self.decor)
                    )
                w.finish()

        row["clip_3s_s"] = _median_time(clip_3s, self.repeats)
        if with_queries:
            step_ticks: list[int] = []

            def feedback() -> None:
                restore(self.aenv, self.step_state)
                filmed = film_planner_step(self.aenv, Move.UP, renderer)  # (0, 0) -> (1, 0)
                step_ticks.append(filmed.step.ticks)

            row["feedback_step_s"] = _median_time(feedback, self.repeats)
            row["feedback_step_ticks"] = step_ticks[-1]
            pref_frames: list[int] = []

            def preference() -> None:
                clips = preference_query(
                    renderer, env, self.expert, TRUE_PHI, PREFERENCE_CANDIDATES, seed=0
                )
                pref_frames[:] = [clip.n_frames for clip, _ in clips]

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
