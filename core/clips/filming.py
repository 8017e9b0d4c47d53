"""Cameras that attach to the clip pipeline's `on_tick` hooks and write frames.

A clip plays in real time: the renderer records a frame every `tick_stride()` 20 Hz
ticks, plus the start and the last tick, so every clip shows where it ended.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from core.envs import CONTACT_MIN_FORCE, TaskEnv
from core.planner.grid import GridSpec
from core.render.camera import CameraLike
from core.render.decor import GridDecor
from core.render.filmer import ClipSink, Filmer
from core.tasks import task_spec


class PreferenceCamera:
    """Films a preference clip: the goal disc (wipe), the force bar with its nominal mark."""

    def __init__(
        self, renderer: Filmer, writer: ClipSink, camera: CameraLike | None = None
    ) -> None:
        self.renderer, self.writer = renderer, writer
        self.camera = camera
        self.stride = renderer.tick_stride()
        self.ticks = 0

    def __call__(self, env: TaskEnv, info: Mapping[str, Any] | None, last: bool) -> None:
        if info is not None:
            self.ticks += 1
        if info is None or last or self.ticks % self.stride == 0:
            spec = task_spec(env.task)
            xy = getattr(env, "goal", None) if spec.clip.goal_disc else None
            goal = None if xy is None else (float(xy[0]), float(xy[1]))
            self.writer.append(
                self.renderer.frame(
                    env.scene,
                    goal_xy=goal,
                    nominal_force=spec.contact.nominal_force(env),
                    camera=spec.camera if self.camera is None else self.camera,
                )
            )


class StepCamera:
    """Films a planner step on the grid: wiped cells tinted (also as the sponge enters
    them while pressing), the current cell outlined, the target marked with an arrow."""

    def __init__(
        self,
        renderer: Filmer,
        writer: ClipSink,
        decor: GridDecor,
        spec: GridSpec,
        camera: CameraLike | None = None,
    ) -> None:
        self.renderer, self.writer = renderer, writer
        self.decor, self.spec = decor, spec
        self.camera = camera
        self.stride = renderer.tick_stride()
        self.ticks = 0
        self.last_frame: Any = None

    def film(self, env: TaskEnv) -> None:
        frame = self.renderer.frame(
            env.scene,
            grid=self.decor,
            nominal_force=task_spec(env.task).contact.nominal_force(env),
            camera=self.camera,
        )
        self.writer.append(frame)
        self.last_frame = frame

    def __call__(self, env: TaskEnv, info: Mapping[str, Any], last: bool) -> None:
        self.ticks += 1
        if float(info["contact_force"]) >= CONTACT_MIN_FORCE:
            x, y = env.scene.tool_pos[:2]
            self.decor = self.decor.with_wiped([self.spec.cell_of(float(x), float(y))])
        if last or self.ticks % self.stride == 0:
            self.film(env)

    def hold(self, frames: int) -> None:
        """Repeat the last frame, so an arrival (or a wall bump) reads before the end."""
        if self.last_frame is None:
            raise ValueError("nothing filmed yet to hold")
        for _ in range(frames):
            self.writer.append(self.last_frame)
