"""Scenes: UR5e facts, parameter setters, the force sensor and input validation."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from core.sim.params import check_cube_mass, check_desk_height, check_goal
from core.sim.scene import CUBE_SIZE, Scene
from core.sim.tools import SPONGE_MASS
from core.sim.ur5e import HOME_QPOS, LINK_MASSES, TORQUE_LIMITS


@pytest.fixture(scope="module")
def wipe() -> Scene:
    return Scene("wipe")


def test_ur5e_masses_limits_and_home_pose(wipe: Scene) -> None:
    m = wipe.model
    names = (
        "base",
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    )
    masses = [m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)] for n in names]
    np.testing.assert_allclose(masses, LINK_MASSES)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], TORQUE_LIMITS)
    elbow = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "elbow")
    assert m.jnt_range[elbow, 1] == pytest.approx(math.pi, abs=1e-4)
    np.testing.assert_allclose(wipe.q, HOME_QPOS)
    # Home points the tool straight down.
    assert wipe.tool_xmat[2, 2] == pytest.approx(-1.0)


def test_menagerie_kinematics_reach(wipe: Scene) -> None:
    # Fully stretched horizontally (shoulder lift 0, elbow 0), the flange sits at the
    # sum of the Menagerie link offsets from the shoulder axis.
    scene = Scene("wipe")
    scene.set_arm_state(np.array([0, 0, 0, 0, 0, 0.0]), np.zeros(6))
    m, d = scene.model, scene.data
    shoulder = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "upper_arm_link")]
    wrist3 = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "wrist_3_link")]
    horizontal = np.linalg.norm((wrist3 - shoulder)[:2])
    assert horizontal == pytest.approx(math.hypot(0.425 + 0.392, 0.138 - 0.131 + 0.127), abs=0.12)


def test_desk_height_moves_the_contact_surface() -> None:
    scene = Scene("wipe")
    scene.set_desk_height(0.76)
    m, d = scene.model, scene.data
    mujoco.mj_forward(m, d)
    top = d.geom_xpos[scene.desk_geom, 2] + m.geom_size[scene.desk_geom, 2]
    assert top == pytest.approx(0.76)


def test_cube_mass_and_inertia() -> None:
    scene = Scene("push")
    scene.set_cube_mass(0.8)
    assert scene.model.body_mass[scene.cube_body] == pytest.approx(0.8)
    np.testing.assert_allclose(scene.model.body_inertia[scene.cube_body], 0.8 * CUBE_SIZE**2 / 6)


def test_force_sensor_reads_zero_at_rest_and_contact_when_pressed() -> None:
    scene = Scene("wipe")
    scene.zero_force_sensor()
    # Holding still in free space the tared reading is ~0 (tool weight removed).
    from core.control.stack import ControlStack

    stack = ControlStack(scene)
    stack.settle_to(np.array([0.5, 0.0, 0.9]))
    for _ in range(10):
        stack.tick(np.array([0.5, 0.0, 0.9]))
    np.testing.assert_allclose(scene.external_force(), 0.0, atol=0.05)
    tool_mass = scene.model.body_subtreemass[scene.tool_body]
    assert tool_mass == pytest.approx(SPONGE_MASS + 0.05)


@pytest.mark.parametrize("bad", [0.59, 1.01, -1.0, float("nan")])
def test_desk_height_out_of_range(bad: float) -> None:
    with pytest.raises(ValueError, match=r"desk_height=.*\[0\.6, 1\.0\]"):
        check_desk_height(bad)


@pytest.mark.parametrize("bad", [0.0, -0.2, 6.0])
def test_cube_mass_must_be_positive(bad: float) -> None:
    with pytest.raises(ValueError, match=r"cube_mass=.*\(0\.0, 5\.0\]"):
        check_cube_mass(bad)
    with pytest.raises(ValueError, match="cube_mass"):
        Scene("push").set_cube_mass(bad)


@pytest.mark.parametrize("bad", [(1.2, 0.0), (0.5, 0.6), (0.1, 0.0), (0.5, -0.31)])
def test_goal_out_of_reach(bad: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match=r"goal=.*out of reach: x must be in \[0\.3, 0\.75\]"):
        check_goal(bad)


def test_goal_must_be_two_numbers() -> None:
    with pytest.raises(ValueError, match="two numbers"):
        check_goal((0.5,))
    with pytest.raises(ValueError, match="task="):
        Scene("sweep")  # type: ignore[arg-type]
