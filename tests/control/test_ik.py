"""Differential IK reaches poses over the workspace, pointing the tool down."""

from __future__ import annotations

import numpy as np
import pytest

from core.control.ik import orientation_error
from core.control.stack import ControlStack
from core.sim.params import WORKSPACE_X, WORKSPACE_Y
from core.sim.scene import Scene


@pytest.mark.parametrize("x", WORKSPACE_X)
@pytest.mark.parametrize("y", WORKSPACE_Y)
@pytest.mark.parametrize("z", [0.74, 0.90])
def test_ik_reaches_workspace_corners(x: float, y: float, z: float) -> None:
    scene = Scene("wipe")
    stack = ControlStack(scene)
    target = np.array([x, y, z])
    q, err = stack.ik.solve(scene.q.copy(), target, stack.R_des)
    pos, R = stack.ik.forward(q)
    assert err < 1e-4
    np.testing.assert_allclose(pos, target, atol=1e-4)
    assert R[2, 2] == pytest.approx(-1.0, abs=1e-4)  # tool z axis points down


def test_orientation_error_is_zero_at_target_and_small_angle_exact() -> None:
    R = np.eye(3)
    assert np.allclose(orientation_error(R, R), 0.0)
    a = 1e-3
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(orientation_error(R, Rz), [0, 0, a], atol=1e-9)


def test_unreachable_pose_is_a_value_error() -> None:
    stack = ControlStack(Scene("wipe"))
    with pytest.raises(ValueError, match="out of reach"):
        stack.settle_to(np.array([1.6, 0.0, 0.8]))
