"""SoftmaxPolicy: probabilities, the explicit gradient and JSON round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.planner.policy import SoftmaxPolicy


def test_probs_follow_temperature() -> None:
    theta = np.zeros((2, 2))
    theta[1] = [2 * np.log(3.0), 0.0]
    policy = SoftmaxPolicy(2, 2, temperature=2.0, theta=theta)
    np.testing.assert_allclose(policy.probs(1), [0.75, 0.25])
    np.testing.assert_allclose(policy.probs(0), [0.5, 0.5])
    assert policy.greedy(1) == 0


def test_grad_log_prob_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    policy = SoftmaxPolicy(3, 4, temperature=0.7, theta=rng.normal(size=(3, 4)))
    s, a, eps = 1, 2, 1e-6
    numeric = np.zeros_like(policy.theta)
    for idx in np.ndindex(policy.theta.shape):
        bumped = policy.theta.copy()
        bumped[idx] += eps
        up = np.log(SoftmaxPolicy(3, 4, 0.7, bumped).probs(s)[a])
        bumped[idx] -= 2 * eps
        down = np.log(SoftmaxPolicy(3, 4, 0.7, bumped).probs(s)[a])
        numeric[idx] = (up - down) / (2 * eps)
    grad = policy.grad_log_prob(s, a)
    np.testing.assert_allclose(grad, numeric, atol=1e-7)
    assert not grad[[0, 2]].any()


def test_sample_is_reproducible_and_in_range() -> None:
    policy = SoftmaxPolicy(5)
    draws = [policy.sample(0, np.random.default_rng(7)) for _ in range(3)]
    assert len(set(draws)) == 1 and 0 <= draws[0] < 4


def test_json_round_trip() -> None:
    policy = SoftmaxPolicy(4, 4, temperature=0.5, theta=np.arange(16.0).reshape(4, 4))
    restored = SoftmaxPolicy.from_dict(json.loads(json.dumps(policy.to_dict())))
    np.testing.assert_array_equal(restored.theta, policy.theta)
    assert restored.temperature == 0.5


def test_bad_config_is_rejected() -> None:
    with pytest.raises(ValueError):
        SoftmaxPolicy(4, temperature=0.0)
    with pytest.raises(ValueError):
        SoftmaxPolicy(4, 4, theta=np.zeros((3, 4)))
