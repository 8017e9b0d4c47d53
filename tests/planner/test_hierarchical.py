"""Hierarchical COACH through the control stack, and the worker-facing API (online.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from core.envs import SAFE_MAX_FORCE
from core.humans.feedback import ScriptedFeedbackTeacher
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.coach import CoachConfig, coach_update
from core.planner.grid import GridSpec, GridWorld, Move
from core.planner.hierarchical import HierarchicalConfig, train_hierarchical
from core.planner.online import apply_feedback_row, plan_next_move
from core.planner.policy import SoftmaxPolicy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def aenv3() -> AbstractEnv:
    return AbstractEnv(config=AbstractEnvConfig(rows=3, cols=3))


def test_coach_through_physics_beats_the_untrained_planner(aenv3: AbstractEnv) -> None:
    # 3 x 3 grid, 12 episodes: a few seconds; the 4 x 4 claim is in tests/experiments.
    cfg = HierarchicalConfig(episodes=12)
    _, log = train_hierarchical(aenv3, cfg, np.random.default_rng(0))
    _, ref = train_hierarchical(
        aenv3, HierarchicalConfig(episodes=12, learn=False), np.random.default_rng(0)
    )
    assert np.mean(log.coverage[-4:]) > np.mean(ref.coverage[-4:])
    assert np.mean([m.steps for m in log.metrics[-4:]]) < 27  # finishes before the budget
    assert all(m.max_contact_force < SAFE_MAX_FORCE for m in log.metrics)
    assert min(m.in_band_fraction for m in log.metrics) > 0.99
    assert sum(log.feedback_nonzero) == sum(m.steps for m in log.metrics)  # perfect teacher
    assert all(m.coverage == m.contact_coverage for m in log.metrics)


def test_delayed_feedback_is_credited_to_the_step_it_judges(aenv3: AbstractEnv) -> None:
    cfg = HierarchicalConfig(episodes=10)
    late = ScriptedFeedbackTeacher(delay=2)
    _, log = train_hierarchical(aenv3, cfg, np.random.default_rng(1), teacher=late)
    # Every step is judged exactly once, the last two by the end-of-episode flush.
    assert [t.total for t in log.feedback] == [m.steps for m in log.metrics]
    assert np.mean(log.coverage[-4:]) >= 0.85


def test_plan_next_move_and_apply_feedback_row_match_coach_update() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    policy = SoftmaxPolicy(world.n_states)
    plan = plan_next_move(policy, world, np.random.default_rng(0))
    assert plan.state == world.state_index() and plan.goal_cell == world.target(plan.move)
    assert plan.goal_xy == world.spec.cell_center(*plan.goal_cell)
    cfg = CoachConfig()
    trace = np.zeros_like(policy.theta)
    row = {"state": plan.state, "action": int(plan.move), "feedback": 1}
    theta, new_trace = apply_feedback_row(policy.theta, trace, row, cfg)
    expected, _ = coach_update(policy.theta, trace, plan.state, int(plan.move), 1, cfg)
    np.testing.assert_array_equal(theta, expected)
    assert not policy.theta.any()  # pure: the stored θ is untouched
    greedy = plan_next_move(SoftmaxPolicy(world.n_states, theta=theta), world, None, True)  # type: ignore[arg-type]
    assert greedy.move == plan.move == Move(int(np.argmax(theta[plan.state])))
    assert new_trace[plan.state].any()


@pytest.mark.parametrize("bad", [2, -2, 0.5, "1", None, True])
def test_a_stored_row_with_bad_feedback_is_rejected(bad: object) -> None:
    theta = np.zeros((4, 4))
    with pytest.raises(ValueError, match="feedback"):
        apply_feedback_row(theta, theta, {"state": 0, "action": 1, "feedback": bad}, CoachConfig())


@pytest.mark.parametrize("row", [{"state": 9, "action": 0}, {"state": 0, "action": True}, {}])
def test_a_stored_row_with_bad_indices_is_rejected(row: dict[str, object]) -> None:
    theta = np.zeros((4, 4))
    with pytest.raises(ValueError, match="row"):
        apply_feedback_row(theta, theta, {**row, "feedback": 1}, CoachConfig())
