"""The task table: `TASKS["push"].clip_ticks`, `.candidates()`, `.camera`, `.meter(env)`.

Each task lives in its own module; this table is the one place that lists them.
"""

from __future__ import annotations

from core.tasks.candidates import CandidateSet, cube_masses, desk_heights
from core.tasks.push import PUSH
from core.tasks.spec import ClipMeter, TaskEnv, TaskSpec
from core.tasks.wipe import WIPE
from core.types import TASK_NAMES, Task, check_task

TASKS: dict[Task, TaskSpec] = {WIPE.name: WIPE, PUSH.name: PUSH}
assert tuple(TASKS) == TASK_NAMES


def task_spec(task: str) -> TaskSpec:
    """The spec of `task`; ValueError listing the tasks for an unknown name."""
    return TASKS[check_task(task)]


def make_env(task: str, **kwargs: object) -> TaskEnv:
    """A fresh environment for `task` (no rendering unless asked)."""
    return task_spec(task).make_env(**kwargs)


def candidates_for(task: str) -> CandidateSet:
    """The SI candidate set Φ of a task: desk heights (wipe) or cube masses (push)."""
    return task_spec(task).candidates()


def phi_range(task: str) -> tuple[float, float]:
    """The continuous φ range that Φ covers (training data and true worlds come from it)."""
    values = candidates_for(task).values
    return float(values[0]), float(values[-1])


def phi_option(task: str) -> str:
    """The `reset` option naming φ for the task's env."""
    return task_spec(task).phi_option


__all__ = [
    "TASKS",
    "CandidateSet",
    "ClipMeter",
    "TaskEnv",
    "TaskSpec",
    "candidates_for",
    "cube_masses",
    "desk_heights",
    "make_env",
    "phi_option",
    "phi_range",
    "task_spec",
]
