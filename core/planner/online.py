"""What a server's COACH worker calls: plan the next step, apply a stored feedback row.

A session keeps θ (`SoftmaxPolicy.to_dict()`), the trace e and the GridWorld. Per step::

    plan = plan_next_move(policy, aenv.world, rng)      # state, move, goal cell, goal xy
    step = aenv.step(plan.move)                         # the arm executes it in MuJoCo
    store(step.to_row())                                # the participant rates it later
    ...
    theta, trace = apply_feedback_row(theta, trace, row_with_feedback, cfg)

`apply_feedback_row` is `coach_update` on the row's (state, action, feedback): pure,
so rows can be replayed in order to rebuild a model version.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.planner.coach import CoachConfig, coach_update
from core.planner.grid import Cell, GridWorld, Move
from core.planner.policy import SoftmaxPolicy
from core.types import FloatArray


@dataclass(frozen=True)
class PlannedMove:
    """π_abstract's choice for the current grid state, and the goal it hands π_actual."""

    state: int
    move: Move
    goal_cell: Cell
    goal_xy: tuple[float, float]


def plan_next_move(
    policy: SoftmaxPolicy, world: GridWorld, rng: np.random.Generator, greedy: bool = False
) -> PlannedMove:
    """Sample (or take the greedy) move for `world`'s state; changes nothing."""
    state = world.state_index()
    if not 0 <= state < policy.n_states:
        raise ValueError(f"state {state} is outside the policy's {policy.n_states} states")
    action = policy.greedy(state) if greedy else policy.sample(state, rng)
    goal = world.target(Move(action))
    return PlannedMove(state, Move(action), goal, world.spec.cell_center(*goal))


def _index(row: Mapping[str, Any], key: str, size: int) -> int:
    value = row.get(key)
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 0 <= value < size:
        raise ValueError(f"row[{key!r}] must be an int in 0..{size - 1}, got {value!r}")
    return int(value)


def apply_feedback_row(
    theta: FloatArray, trace: FloatArray, row: Mapping[str, Any], cfg: CoachConfig
) -> tuple[FloatArray, FloatArray]:
    """COACH (Eq 1) for one stored row {"state", "action", "feedback"}; returns new (θ, e).

    Raises ValueError for a feedback outside {-1, 0, 1} (2, 0.5, "1", None, True, ...)
    or a state/action index outside θ's shape.
    """
    state = _index(row, "state", theta.shape[0])
    action = _index(row, "action", theta.shape[1])
    return coach_update(theta, trace, state, action, row.get("feedback"), cfg)  # type: ignore[arg-type]
