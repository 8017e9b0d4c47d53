"""COACH (Eq 1) against hand-computed numbers, traces, purity, validation, late feedback."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from core.planner.coach import CoachConfig, CoachLearner, coach_update
from core.planner.policy import SoftmaxPolicy


def test_eq1_matches_a_hand_computed_gradient() -> None:
    # State 1 has θ = [2 ln 3, 0] at temperature 2, so π(·|1) = [0.75, 0.25].
    # ∇log π(a=1|s=1) row 1 = ([0, 1] - [0.75, 0.25]) / 2 = [-0.375, 0.375].
    # With α = 0.2 and f = -1: Δθ[1] = [+0.075, -0.075]; row 0 untouched.
    theta = np.array([[0.0, 0.0], [2 * math.log(3.0), 0.0]])
    cfg = CoachConfig(alpha=0.2, temperature=2.0)
    new_theta, trace = coach_update(theta, np.zeros_like(theta), 1, 1, -1, cfg)
    expected = np.array([[0.0, 0.0], [2 * math.log(3.0) + 0.075, -0.075]])
    np.testing.assert_allclose(new_theta, expected)
    np.testing.assert_allclose(trace, [[0.0, 0.0], [-0.375, 0.375]])


def test_eq1_four_actions_uniform() -> None:
    # θ = 0, T = 1: π = 1/4 each. a = 2, f = +1, α = 0.5:
    # Δθ[0] = 0.5 * ([0, 0, 1, 0] - 0.25) = [-0.125, -0.125, 0.375, -0.125].
    theta = np.zeros((2, 4))
    new_theta, _ = coach_update(theta, np.zeros_like(theta), 0, 2, 1, CoachConfig(alpha=0.5))
    np.testing.assert_allclose(new_theta[0], [-0.125, -0.125, 0.375, -0.125])
    assert not new_theta[1].any()


def test_zero_feedback_leaves_theta_unchanged() -> None:
    theta = np.array([[0.3, -0.1], [1.0, 2.0]])
    trace = np.full_like(theta, 0.5)
    new_theta, _ = coach_update(theta, trace, 0, 1, 0, CoachConfig(trace_decay=0.5))
    np.testing.assert_array_equal(new_theta, theta)


def test_trace_decays_by_lambda_and_accumulates() -> None:
    # λ = 0.5, α = 0.1, T = 1, θ = 0 throughout the silent steps.
    cfg = CoachConfig(alpha=0.1, trace_decay=0.5, temperature=1.0)
    theta, trace = np.zeros((2, 2)), np.zeros((2, 2))
    theta, trace = coach_update(theta, trace, 0, 0, 0, cfg)
    np.testing.assert_allclose(trace, [[0.5, -0.5], [0.0, 0.0]])
    theta, trace = coach_update(theta, trace, 1, 1, 0, cfg)
    np.testing.assert_allclose(trace, [[0.25, -0.25], [-0.5, 0.5]])
    theta, trace = coach_update(theta, trace, 1, 1, 1, cfg)
    np.testing.assert_allclose(trace, [[0.125, -0.125], [-0.75, 0.75]])
    np.testing.assert_allclose(theta, [[0.0125, -0.0125], [-0.075, 0.075]])


def test_pure_function_does_not_mutate_inputs() -> None:
    theta = np.array([[0.3, -0.1], [1.0, 2.0]])
    trace = np.array([[0.1, 0.2], [0.3, 0.4]])
    theta0, trace0 = theta.copy(), trace.copy()
    new_theta, new_trace = coach_update(theta, trace, 1, 0, 1, CoachConfig(trace_decay=0.9))
    np.testing.assert_array_equal(theta, theta0)
    np.testing.assert_array_equal(trace, trace0)
    assert new_theta is not theta and new_trace is not trace
    zero_theta, _ = coach_update(theta, trace, 1, 0, 0, CoachConfig())
    assert zero_theta is not theta


@pytest.mark.parametrize("bad", [2, -2, 0.5, 1.0, "1", None, True, False])
def test_feedback_validation(bad: object) -> None:
    theta = np.zeros((2, 2))
    with pytest.raises(ValueError, match=re.escape(repr(bad))):
        coach_update(theta, theta, 0, 0, bad, CoachConfig())  # type: ignore[arg-type]


def test_numpy_int_feedback_is_accepted() -> None:
    theta = np.zeros((2, 2))
    new_theta, _ = coach_update(theta, theta, 0, 0, np.int64(1), CoachConfig())  # type: ignore[arg-type]
    assert new_theta[0, 0] > 0


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="trace_decay"):
        CoachConfig(trace_decay=1.0)
    with pytest.raises(ValueError, match="alpha"):
        CoachConfig(alpha=0.0)


def test_learner_delayed_feedback_credits_the_earlier_step() -> None:
    cfg = CoachConfig(alpha=0.5)
    learner = CoachLearner.fresh(3, cfg)
    learner.update(0, 2, 0)
    learner.update(1, 1, 0)
    learner.update_delayed(1, steps_back=1)
    on_time, _ = coach_update(np.zeros((3, 4)), np.zeros((3, 4)), 0, 2, 1, cfg)
    np.testing.assert_allclose(learner.policy.theta, on_time)
    with pytest.raises(ValueError, match="steps_back"):
        learner.update_delayed(1, steps_back=2)
    learner.start_episode()
    assert not learner.trace.any()
    with pytest.raises(ValueError, match="steps_back"):
        learner.update_delayed(-1, steps_back=0)


def test_learner_rejects_mismatched_temperature() -> None:
    with pytest.raises(ValueError, match="temperature"):
        CoachLearner(SoftmaxPolicy(3, temperature=0.5), CoachConfig(temperature=1.0))
