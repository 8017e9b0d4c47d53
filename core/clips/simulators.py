"""What a render worker keeps alive: envs, a controller and a renderer per clip kind.

`FeedbackSimulator` resumes feedback episodes from snapshots and films the branch of
each possible next move (`film_planner_step`); `PreferenceSimulator` films preference
clips (`run_preference_clip`). Neither touches a store: they take and return values.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.clips.feedback import film_planner_step, wiped_cells
from core.clips.filming import PreferenceCamera
from core.clips.preference import PreferenceRun, run_preference_clip
from core.clips.snapshot import restore, snapshot
from core.envs import TaskEnv
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import Move
from core.policy.controller import LowLevelController
from core.render.filmer import Filmer, FinishedClip
from core.render.renderer import SERVER_FPS, SERVER_PRESET, ClipRenderer
from core.sim.params import DESK_HEIGHT_DEFAULT
from core.tasks import TASKS, make_env
from core.types import Task


def worker_renderer(clip_dir: Path | str, width: int, height: int) -> ClipRenderer:
    """The render worker's ClipRenderer: 10 fps (a frame every second 20 Hz tick, still
    real time), x264 `ultrafast` on one thread, a plain floor (no texture sampling);
    each measured in docs/server.md."""
    return ClipRenderer(
        clip_dir,
        width,
        height,
        fps=SERVER_FPS,
        preset=SERVER_PRESET,
        tune=None,
        threads=1,
        textures=False,
    )


# -- feedback steps -----------------------------------------------------------------------


@dataclass(frozen=True)
class FeedbackGrid:
    """The grid of a feedback study."""

    rows: int
    cols: int
    episode_steps: int
    desk_height: float = DESK_HEIGHT_DEFAULT


@dataclass
class BranchResult:
    """One rendered planner step: its clip, what happened, and the state after it."""

    clip: FinishedClip
    row: dict[str, Any]
    """AbstractStep.to_row() plus the grid view (before/after) and the hidden outcome."""
    post_state: bytes
    render_s: float


class FeedbackSimulator:
    """One live AbstractEnv per grid config, restored from snapshots per request."""

    def __init__(self, renderer: Filmer, controller: LowLevelController) -> None:
        self.renderer = renderer
        self.controller = controller
        self._envs: dict[FeedbackGrid, AbstractEnv] = {}

    def env_for(self, grid: FeedbackGrid) -> AbstractEnv:
        aenv = self._envs.get(grid)
        if aenv is None:
            cfg = AbstractEnvConfig(
                rows=grid.rows,
                cols=grid.cols,
                max_steps=grid.episode_steps,
                desk_height=grid.desk_height,
            )
            aenv = AbstractEnv(self.controller, cfg)
            self._envs[grid] = aenv
        return aenv

    def initial_state(self, grid: FeedbackGrid, seed: int) -> bytes:
        """A fresh episode (sponge pressed onto the start cell) as a snapshot."""
        aenv = self.env_for(grid)
        aenv.reset(seed=seed)
        return snapshot(aenv)

    def grid_state(self, grid: FeedbackGrid, state: bytes) -> dict[str, Any]:
        """The abstract state of a snapshot: state index, cell, wiped cells, done."""
        aenv = self.env_for(grid)
        restore(aenv, state)
        w = aenv.world
        return {
            "state": w.state_index(),
            "cell": list(w.cell),
            "wiped": [list(c) for c in wiped_cells(aenv.spec, w.wiped)],
            "done": w.done,
            "coverage": w.n_wiped / aenv.spec.n_cells,
        }

    def render_branch(self, grid: FeedbackGrid, state: bytes, move: int) -> BranchResult:
        """Restore `state`, film planner step `move`, and report the state after it."""
        t0 = time.perf_counter()
        aenv = self.env_for(grid)
        restore(aenv, state)
        filmed = film_planner_step(aenv, move, self.renderer)
        spec, world = aenv.spec, aenv.world
        tr = filmed.step.transition
        row = filmed.step.to_row()
        row.update(
            move_name=Move(move).name.lower(),
            before={
                "cell": list(filmed.before_cell),
                "wiped": [list(c) for c in filmed.before_wiped],
            },
            after={
                "cell": list(tr.cell),
                "wiped": [list(c) for c in wiped_cells(spec, world.wiped)],
                "coverage": world.n_wiped / spec.n_cells,
            },
            episode_metrics=world.metrics().__dict__ if tr.done else None,
        )
        return BranchResult(filmed.clip, row, snapshot(aenv), time.perf_counter() - t0)


# -- preference clips ---------------------------------------------------------------------


@dataclass(frozen=True)
class FilmedPreference:
    """One filmed preference clip and the run behind it."""

    clip: FinishedClip
    run: PreferenceRun


class PreferenceSimulator:
    """Films preference clips; one env per task, kept alive."""

    def __init__(
        self, renderer: Filmer, controller_for: Callable[[Task], LowLevelController]
    ) -> None:
        self.renderer = renderer
        self.controller_for = controller_for
        self._envs: dict[Task, TaskEnv] = {}

    def env_for(self, task: Task) -> TaskEnv:
        env = self._envs.get(task)
        if env is None:
            env = make_env(task)
            self._envs[task] = env
        return env

    def warm_up(self, tasks: tuple[Task, ...] = tuple(TASKS)) -> None:
        """Build each task's env, controller, GL context and encoder once (a short clip),
        so a worker's first real query does not pay ~1-2 s of cold start."""
        for task in tasks:
            values = TASKS[task].candidates().values
            phi = float(values[len(values) // 2])
            self.film(task, phi, phi, 0, max_ticks=5)

    def film(
        self,
        task: Task,
        true_phi: float,
        candidate: float,
        seed: int,
        max_ticks: int | None = None,
    ) -> FilmedPreference:
        """`run_preference_clip` with the camera on."""
        env = self.env_for(task)
        with self.renderer.writer() as writer:
            run = run_preference_clip(
                env,
                self.controller_for(task),
                true_phi,
                candidate,
                seed,
                on_tick=PreferenceCamera(self.renderer, writer),
                max_ticks=max_ticks,
            )
            clip = writer.finish()
        return FilmedPreference(clip, run)
