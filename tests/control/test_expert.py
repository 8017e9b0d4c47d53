"""The push expert P: lag calibration and steering onto the push line."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from core.control.expert import ExpertConfig
from core.envs import PushEnv
from core.policy.features import policy_features


def _push(env: PushEnv, seed: int, mass: float) -> dict[str, object]:
    env.reset(seed=seed, options={"cube_mass": mass})
    info: dict[str, object] = {}
    for _ in range(env.max_steps):
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            break
    return info


def test_effective_friction_rises_and_saturates_at_one_kilogram() -> None:
    cfg = ExpertConfig()
    mus = [cfg.effective_friction(m) for m in np.linspace(0.1, 1.0, 10)]
    assert np.all(np.diff(mus) > 0)
    assert cfg.effective_friction(1.0) == pytest.approx(cfg.push_friction)
    assert cfg.effective_friction(0.0) == pytest.approx(cfg.push_friction - cfg.push_friction_drop)


def test_policy_features_use_the_experts_lag() -> None:
    """π_actual's stroke-end features must describe the same lag μ(m)·m·g/K as P's."""
    env = PushEnv()
    obs, _ = env.reset(seed=0)
    cfg = env.expert
    for m in (0.1, 0.6, 1.0):
        lag = cfg.effective_friction(m) * m * 9.81 / cfg.push_stiffness
        assert np.isclose(policy_features("push", obs, m), lag, rtol=0.0, atol=1e-12).any()


def test_steering_keeps_a_long_push_on_the_line() -> None:
    """A 47 cm push (layout 3014) on which the cube drifts sideways: with the old steering
    (gain 4 /s, 5 cm/s) the pusher lost the cube and started over until time ran out."""
    for mass in (0.5, 0.9):
        assert _push(PushEnv(), 3014, mass)["is_success"]
    weak = dataclasses.replace(ExpertConfig(), steer_gain=4.0, steer_max=0.05)
    assert not _push(PushEnv(expert=weak), 3014, 0.9)["is_success"]
