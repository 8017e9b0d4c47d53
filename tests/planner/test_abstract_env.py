"""AbstractEnv: planner steps executed by the control stack, resync after a miss, forces."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from numpy.typing import NDArray

from core.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE
from core.planner.abstract_env import (
    AbstractEnv,
    AbstractEnvConfig,
    controller_by_name,
)
from core.planner.grid import Move
from core.policy.controller import ExpertController, TaskEnv

torch.set_num_threads(1)


class WrongWayController:
    """π_actual gone wrong: slides along +y (Move.LEFT) whatever the goal, pressing as P does."""

    def action(self, env: TaskEnv, obs: NDArray[np.float64], phi: float) -> NDArray[np.float32]:
        a = env.expert_action(phi)
        a[:2] = (0.0, 1.0)
        return a


@pytest.fixture(scope="module")
def aenv() -> AbstractEnv:
    return AbstractEnv(ExpertController())


def test_expert_steps_arrive_and_wipe_in_the_safe_band(aenv: AbstractEnv) -> None:
    aenv.reset(seed=0)
    moves = [Move.UP, Move.LEFT, Move.DOWN, Move.LEFT, Move.UP]
    for move in moves:
        goal = aenv.world.target(move)
        step = aenv.step(move)
        assert step.arrived and not step.transition.resynced
        assert aenv.world.cell == goal == aenv.spec.cell_of(*aenv.tool_xy)
        assert step.transition.entered_unwiped
        assert 0 < step.ticks < aenv.config.max_ticks_per_step
        # The sponge stays pressed while it slides between cells: that is the wiping.
        assert step.in_band_fraction == 1.0
        assert CONTACT_MIN_FORCE < step.mean_contact_force < step.max_contact_force
        assert step.max_contact_force < SAFE_MAX_FORCE
    m = aenv.metrics()
    assert m.coverage == m.contact_coverage == 6 / 16
    assert (m.steps, m.revisits, m.wall_bumps, m.misses) == (5, 0, 0, 0)
    assert m.in_band_fraction == 1.0 and m.max_contact_force < SAFE_MAX_FORCE
    assert m.ticks == sum(s.ticks for s in aenv._steps_taken)


def test_wall_bump_runs_no_ticks_and_revisit_is_flagged(aenv: AbstractEnv) -> None:
    aenv.reset(seed=0)
    bump = aenv.step(Move.DOWN)
    assert bump.transition.wall_bump and bump.ticks == 0 and aenv.world.cell == (0, 0)
    aenv.step(Move.UP)
    back = aenv.step(Move.DOWN)
    assert back.transition.revisit and back.arrived and aenv.world.cell == (0, 0)
    assert back.outcome.revisit and back.outcome.step_index == 2
    m = aenv.metrics()
    assert (m.wall_bumps, m.revisits, m.steps) == (1, 1, 3)


def test_forced_miss_resyncs_to_the_sponges_true_cell() -> None:
    # The wrong-way controller slides during the reset's settle ticks too: keep them few so
    # that the sponge starts near the start cell (it need not be pressed for this check).
    cfg = AbstractEnvConfig(max_ticks_per_step=15, settle_ticks=10)
    aenv = AbstractEnv(WrongWayController(), cfg)
    aenv.reset(seed=0)
    step = aenv.step(Move.UP)  # aims at (1, 0); the controller slides towards +y instead
    true_cell = aenv.spec.cell_of(*aenv.tool_xy)
    assert not step.arrived and step.ticks == 15
    assert step.goal_cell == (1, 0) and true_cell == (0, 1)
    assert step.transition.resynced and aenv.world.cell == true_cell
    assert aenv.world.is_wiped(*true_cell) and not aenv.world.is_wiped(1, 0)
    assert aenv.metrics().misses == 1
    assert step.next_state == aenv.world.state_index()


def test_tiny_timeout_stops_short_and_resyncs_to_the_start_cell() -> None:
    aenv = AbstractEnv(ExpertController(), AbstractEnvConfig(max_ticks_per_step=2))
    aenv.reset(seed=0)
    step = aenv.step(Move.LEFT)
    assert not step.arrived and step.transition.resynced
    assert aenv.world.cell == aenv.spec.cell_of(*aenv.tool_xy) == (0, 0)
    assert step.transition.revisit  # the teacher sees a step that wiped nothing new


def test_one_wipe_env_lives_across_episodes(aenv: AbstractEnv) -> None:
    env = aenv.env
    aenv.reset(seed=1)
    aenv.step(Move.UP)
    s = aenv.reset(seed=2)
    assert aenv.env is env and aenv.world.cell == (0, 0) and aenv.world.steps == 0
    assert s == aenv.world.state_index()
    assert aenv.spec.cell_of(*aenv.tool_xy) == (0, 0)
    assert aenv.metrics().ticks == 0


def test_step_row_is_json_ready(aenv: AbstractEnv) -> None:
    aenv.reset(seed=0)
    row = aenv.step(Move.UP).to_row()
    assert json.loads(json.dumps(row))["action"] == int(Move.UP)
    assert row["entered_unwiped"] and row["cell"] == [1, 0]


def test_step_after_done_raises() -> None:
    aenv = AbstractEnv(ExpertController(), AbstractEnvConfig(max_steps=1))
    aenv.reset(seed=0)
    assert aenv.step(Move.DOWN).done
    with pytest.raises(RuntimeError):
        aenv.step(Move.UP)


@pytest.mark.parametrize(("rows", "cols"), [(1, 4), (4, 1), (0, 2), (1, 1), (13, 4), (4, 13)])
def test_grid_sizes_below_2x2_or_beyond_reach_are_rejected(rows: int, cols: int) -> None:
    with pytest.raises(ValueError, match=r"rows|cols|beyond"):
        AbstractEnvConfig(rows=rows, cols=cols)


def test_cells_finer_than_the_arm_can_resolve_are_rejected() -> None:
    with pytest.raises(ValueError, match="beyond the desk's reach"):
        AbstractEnvConfig(rows=10, cols=4)  # 32 mm rows


def test_other_grid_sizes_are_fine() -> None:
    for rows, cols in ((2, 2), (3, 5), (6, 6)):
        spec = AbstractEnvConfig(rows=rows, cols=cols).grid_spec()
        assert spec.n_cells == rows * cols


def test_bad_config_values_are_rejected() -> None:
    with pytest.raises(ValueError, match="max_ticks_per_step"):
        AbstractEnvConfig(max_ticks_per_step=0)
    with pytest.raises(ValueError, match="desk_height"):
        AbstractEnvConfig(desk_height=2.0)
    with pytest.raises(ValueError, match="controller"):
        controller_by_name("nope")


def test_controller_by_name_labels_what_runs() -> None:
    controller, label = controller_by_name("expert")
    assert isinstance(controller, ExpertController) and label == "expert"
    _, label = controller_by_name("auto")
    assert label == "pi_actual" or label.startswith("expert (pi_actual unavailable")
