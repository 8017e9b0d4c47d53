"""The low-level controller interface: whatever turns (state, goal, φ) into an action.

π_actual (learned, `core.policy`) and the scripted expert P both satisfy it, so the
planner, the preference clips and the experiments take either one.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from core.envs import TaskEnv


class LowLevelController(Protocol):
    """Maps the env's current observation and a believed φ to a normalised action."""

    def action(self, env: TaskEnv, obs: NDArray[np.float64], phi: float) -> NDArray[np.float32]:
        """The next action for `env` (its goal/target is part of `obs`), believing φ = phi."""
        ...


class ExpertController:
    """The position-controlled expert P, told φ = phi (the truth, or a candidate)."""

    def action(self, env: TaskEnv, obs: NDArray[np.float64], phi: float) -> NDArray[np.float32]:
        return env.expert_action(phi)
