"""Names shared by every layer of core: one definition each."""

from __future__ import annotations

from typing import Literal, cast

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
"""A float64 array: observations, states, slices, weights."""

Task = Literal["wipe", "push"]
"""The two tasks: wiping a desk (φ = desk height) and pushing a cube (φ = cube mass)."""
TASK_NAMES: tuple[Task, ...] = ("wipe", "push")


def check_task(task: str) -> Task:
    """Return `task` if it names a task, else raise ValueError listing the names."""
    if task not in TASK_NAMES:
        raise ValueError(f"task={task!r}: task must be one of {list(TASK_NAMES)}")
    return cast(Task, task)
