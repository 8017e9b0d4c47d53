"""The preference clip: π_actual believing one candidate φ_i in the true world.

`run_preference_clip` is the one definition of what a preference clip is. The paper
figures (Fig 4b, Fig 5), the server's render workers, the benchmarks and the simulated
participants all run it; a camera attaches through `on_tick`, so filming never changes
what happens in a clip. The clip's rules come from the task table: at most
`TASKS[task].clip_ticks` 20 Hz ticks, ended sooner by the task's `ClipMeter` (a push
clip ends once the pushed cube and the robot rest).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.envs import TaskEnv
from core.humans.outcomes import ClipOutcome
from core.policy.controller import LowLevelController
from core.tasks import task_spec
from core.types import FloatArray

ClipTickHook = Callable[[TaskEnv, "Mapping[str, Any] | None", bool], None]
"""`on_tick(env, info, last)`: once on the start state (info None), then after each tick."""


@dataclass(frozen=True)
class PreferenceRun:
    """One preference clip as simulated: what a viewer saw, and the trajectory behind it."""

    candidate: float
    """The φ the controller believed."""
    outcome: ClipOutcome
    observations: FloatArray
    """(T, obs_dim): the observation before each tick's action."""
    actions: FloatArray
    """(T, 3): the normalised x_0 velocity commanded at each tick."""

    @property
    def ticks(self) -> int:
        return int(self.actions.shape[0])


def run_preference_clip(
    env: TaskEnv,
    controller: LowLevelController,
    true_phi: float,
    candidate: float,
    seed: int,
    *,
    on_tick: ClipTickHook | None = None,
    max_ticks: int | None = None,
) -> PreferenceRun:
    """Reset `env` to the world (`true_phi`, `seed`) and run `controller` believing
    `candidate` for the task's clip length (or `max_ticks`, for short test clips).

    The same (task, true φ, candidate, seed) always gives the same clip: the start state
    is the seeded reset, and `on_tick` only reads the state.
    """
    spec = task_spec(env.task)
    for name, value in (("true_phi", true_phi), ("candidate", candidate)):
        if not math.isfinite(value):
            raise ValueError(f"{name}={value!r} must be finite")
    ticks = spec.clip_ticks if max_ticks is None else max_ticks
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
        raise ValueError(f"max_ticks={ticks!r} must be an int >= 1")
    obs, _ = env.reset(seed=seed, options=spec.reset_options(true_phi))
    meter = spec.meter(env)
    if on_tick is not None:
        on_tick(env, None, False)
    observations, actions = [], []
    for tick in range(1, ticks + 1):
        action = controller.action(env, obs, candidate)
        observations.append(obs)
        actions.append(np.asarray(action, dtype=np.float64))
        obs, _, _, truncated, info = env.step(action)
        # Not `terminated`: a clip shows where things come to rest, past success.
        last = meter.tick(env, info) or truncated or tick == ticks
        if on_tick is not None:
            on_tick(env, info, last)
        if last:
            break
    return PreferenceRun(
        float(candidate), meter.outcome(), np.array(observations), np.array(actions)
    )
