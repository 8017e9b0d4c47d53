"""The stack's compiled per-update log equals the scene's reference computation."""

from __future__ import annotations

import numpy as np
import pytest

from core.envs import PushEnv, WipeEnv


def test_tool_contact_fz_matches_scene_wipe() -> None:
    env = WipeEnv()
    env.reset(seed=1)
    touched = 0
    for t in range(40):
        env.step(np.array([0.5, 0.3, -1.0]) if t < 20 else np.array([-0.5, 0.8, 0.2]))
        ref = float(env.scene.tool_contact_force()[2])
        assert env.stack.tool_contact_fz() == pytest.approx(ref, abs=1e-9)
        touched += ref != 0.0
    assert touched > 10  # the sponge was pressed onto the desk


def test_tool_contact_fz_matches_scene_push() -> None:
    env = PushEnv()
    env.reset(seed=2)
    touched = 0
    for _ in range(120):
        env.step(env.expert_action())
        ref = float(env.scene.tool_contact_force()[2])
        assert env.stack.tool_contact_fz() == pytest.approx(ref, abs=1e-9)
        touched += ref != 0.0
    assert touched > 10  # the pusher touched the cube
