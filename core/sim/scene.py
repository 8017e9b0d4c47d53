"""Scenes for the two tasks and named accessors on their physics.

`build_scene_xml` writes the MJCF; `Scene` wraps a compiled model with accessors
in the spirit of dm_control's named physics (tool pose, flange force, cube state),
indexing joints through jnt_qposadr/jnt_dofadr so a free-joint cube shifts nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numba
import numpy as np

from core.sim.params import (
    CUBE_MASS_DEFAULT,
    DESK_HEIGHT_DEFAULT,
    check_cube_mass,
    check_desk_height,
)
from core.sim.tools import ToolSpec, pusher, sponge
from core.sim.ur5e import (
    HOME_QPOS,
    JOINT_ARMATURE,
    JOINT_NAMES,
    ur5e_actuator_xml,
    ur5e_body_xml,
    ur5e_sensor_xml,
)
from core.types import FloatArray, Task, check_task

TIMESTEP = 0.002
"""Physics step (s): 500 Hz, the rate SPD runs at."""
BASE_POS = (0.0, 0.0, 0.80)
"""Arm base on a pedestal beside the desk, level with a typical desk top.

The base is yawed so that the home pose reaches out along +x, over the desk."""
DESK_CENTER_XY = (0.55, 0.0)
DESK_HALF_EXTENTS = (0.40, 0.55, 0.025)
"""Desk top slab half sizes (m): 0.8 x 1.1 m, 5 cm thick."""
CUBE_SIZE = 0.05
CUBE_FRICTION = 0.5


@dataclass(frozen=True)
class SceneSpec:
    """What one task puts on the desk."""

    tool: ToolSpec
    tool_geom: str
    """Name of the tool's contact geom (the sponge or the pusher)."""
    cube: bool
    """A free 50 mm cube on the desk (push)."""
    goal_alpha: float
    """Opacity of the red goal marker (wipe shows where the sponge heads)."""
    target_alpha: float
    """Opacity of the green target disc (push shows where the cube should go)."""


SCENES: dict[Task, SceneSpec] = {
    "wipe": SceneSpec(sponge(), "sponge", cube=False, goal_alpha=0.9, target_alpha=0.0),
    "push": SceneSpec(pusher(), "pusher", cube=True, goal_alpha=0.0, target_alpha=1.0),
}


def build_scene_xml(task: Task) -> str:
    """MJCF of the UR5e over the desk, with the task's tool (and the cube for Push)."""
    spec = SCENES[check_task(task)]
    tool = spec.tool
    dx, dy = DESK_CENTER_XY
    hx, hy, hz = DESK_HALF_EXTENTS
    top = DESK_HEIGHT_DEFAULT
    half_cube = CUBE_SIZE / 2
    cube = ""
    if spec.cube:
        inertia = CUBE_MASS_DEFAULT * CUBE_SIZE**2 / 6
        cube = f"""
    <body name="cube" pos="{dx} 0 {top + half_cube}">
      <freejoint name="cube"/>
      <inertial mass="{CUBE_MASS_DEFAULT}" pos="0 0 0"
                diaginertia="{inertia} {inertia} {inertia}"/>
      <geom name="cube" type="box" size="{half_cube} {half_cube} {half_cube}"
            rgba="0.85 0.25 0.2 1" friction="{CUBE_FRICTION} 0.005 0.0001" condim="3"/>
    </body>"""
    return f"""
<mujoco model="coachlab_{task}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="Euler" cone="pyramidal"/>
  <size memory="4M"/>
  <visual>
    <quality shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>
  <default>
    <joint armature="{JOINT_ARMATURE}" damping="0"/>
    <default class="link">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.85 0.85 0.85"
             rgb2="0.75 0.75 0.75" width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="6 6"/>
    <material name="desk" rgba="0.55 0.4 0.28 1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0.5 -1.0 2.5" dir="0 0.4 -1" directional="true" castshadow="false"/>
    <light name="fill" pos="-0.5 1 2" dir="0.3 -0.3 -1" directional="true"
           diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor" contype="0"
          conaffinity="0"/>
    <geom name="pedestal" type="cylinder" size="0.08 {BASE_POS[2] / 2}"
          pos="{BASE_POS[0]} {BASE_POS[1]} {BASE_POS[2] / 2}" rgba="0.2 0.2 0.22 1"
          contype="0" conaffinity="0"/>
    <geom name="desk" type="box" size="{hx} {hy} {hz}" pos="{dx} {dy} {top - hz}"
          material="desk" friction="0.6 0.005 0.0001" contype="1" conaffinity="1"/>
    <site name="goal" pos="{dx} 0 {top + 0.001}" size="0.012"
          rgba="1 0.1 0.1 {spec.goal_alpha}" type="sphere"/>
    <site name="target" pos="{dx} 0.1 {top + 0.0005}" size="0.02 0.0005"
          type="cylinder" rgba="0.1 0.8 0.2 {spec.target_alpha}"/>
    <camera name="desk_cam" pos="0.5 -0.95 1.30" xyaxes="1 0 0 0 0.447 0.894" fovy="50"/>
    <camera name="side_cam" pos="0.5 -1.4 1.0" xyaxes="1 0 0 0 0.1 1"/>
    {ur5e_body_xml(tool.xml, BASE_POS)}
    {cube}
  </worldbody>
  <actuator>
      {ur5e_actuator_xml()}
  </actuator>
  <sensor>
      {ur5e_sensor_xml()}
  </sensor>
  <keyframe>
    <key name="home" qpos="{" ".join(f"{v:.6f}" for v in HOME_QPOS)}{
        " " + " ".join(f"{v}" for v in (dx, 0.0, top + half_cube, 1, 0, 0, 0)) if spec.cube else ""
    }"/>
  </keyframe>
</mujoco>
"""


@numba.njit(cache=True)
def _bias_minus_rotated(bias: FloatArray, R: FloatArray, f: FloatArray, out: FloatArray) -> None:
    for i in range(3):
        out[i] = bias[i] - (R[i, 0] * f[0] + R[i, 1] * f[1] + R[i, 2] * f[2])


class Scene:
    """A compiled task scene plus named state accessors and parameter setters."""

    def __init__(self, task: Task) -> None:
        self.task: Task = task
        self.model = mujoco.MjModel.from_xml_string(build_scene_xml(task))
        self.data = mujoco.MjData(self.model)
        m = self.model
        joint_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
        self.qpos_adr = np.array([m.jnt_qposadr[j] for j in joint_ids])
        self.dof_adr = np.array([m.jnt_dofadr[j] for j in joint_ids])
        # The arm's dofs are contiguous (it is the first tree); slices beat fancy indexing.
        self.qpos_slice = slice(int(self.qpos_adr[0]), int(self.qpos_adr[0]) + 6)
        self.dof_slice = slice(int(self.dof_adr[0]), int(self.dof_adr[0]) + 6)
        if not (np.diff(self.qpos_adr) == 1).all() or not (np.diff(self.dof_adr) == 1).all():
            raise RuntimeError("arm joints are expected to be contiguous in qpos and qvel")
        self.tool_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool_tip")
        self.flange_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "flange")
        self.goal_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal")
        self.target_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "target")
        self.desk_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "desk")
        self.tool_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tool")
        self.spec = SCENES[task]
        self.tool_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, self.spec.tool_geom)
        force_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "flange_force")
        self.force_adr = int(m.sensor_adr[force_id])
        self.cube_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "cube")
        self.cube_qpos_adr = -1
        if self.cube_body >= 0:
            cube_joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "cube")
            self.cube_qpos_adr = int(m.jnt_qposadr[cube_joint])
            self.cube_dof_adr = int(m.jnt_dofadr[cube_joint])
        self.desk_height = DESK_HEIGHT_DEFAULT
        self.cube_mass = CUBE_MASS_DEFAULT if self.spec.cube else 0.0
        self._force_bias = np.zeros(3)
        # Views into MjData for the force path (valid for the data's lifetime).
        self._force_site = self.data.sensordata[self.force_adr : self.force_adr + 3]
        self._flange_R = self.data.site_xmat[self.flange_site].reshape(3, 3)
        self._contact_buf = np.zeros(6)
        self.reset_home()
        self.home_tool_xmat = self.tool_xmat.copy()
        """Tool orientation at the home pose (pointing straight down): the working pose."""

    # -- parameters -------------------------------------------------------------------
    def set_desk_height(self, height: float) -> None:
        """Move the desk top to `height` (m); the goal and target markers follow."""
        height = check_desk_height(height)
        m = self.model
        m.geom_pos[self.desk_geom, 2] = height - DESK_HALF_EXTENTS[2]
        m.site_pos[self.goal_site, 2] = height + 0.001
        m.site_pos[self.target_site, 2] = height + 0.0005
        self.desk_height = height

    def set_cube_mass(self, mass: float) -> None:
        """Set the cube's mass (kg) and its inertia as a solid 50 mm cube."""
        if self.cube_body < 0:
            raise ValueError("cube_mass applies to the push scene only")
        mass = check_cube_mass(mass)
        self.model.body_mass[self.cube_body] = mass
        self.model.body_inertia[self.cube_body] = mass * CUBE_SIZE**2 / 6
        mujoco.mj_setConst(self.model, self.data)
        self.cube_mass = mass

    # -- state ------------------------------------------------------------------------
    def reset_home(self) -> None:
        """Arm at the home pose, at rest; cube (if any) on the desk at the centre."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_slice] = 0.0
        self.set_arm_state(np.array(HOME_QPOS), np.zeros(6))
        if self.cube_body >= 0:
            self.set_cube_xy(np.array(DESK_CENTER_XY))

    def set_arm_state(self, q: FloatArray, qd: FloatArray) -> None:
        self.data.qpos[self.qpos_slice] = q
        self.data.qvel[self.dof_slice] = qd
        mujoco.mj_forward(self.model, self.data)

    def set_cube_xy(self, xy: FloatArray) -> None:
        adr = self.cube_qpos_adr
        self.data.qpos[adr : adr + 3] = (xy[0], xy[1], self.desk_height + CUBE_SIZE / 2)
        self.data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self.cube_dof_adr : self.cube_dof_adr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> FloatArray:
        return self.data.qpos[self.qpos_slice]

    @property
    def qd(self) -> FloatArray:
        return self.data.qvel[self.dof_slice]

    @property
    def tool_pos(self) -> FloatArray:
        return self.data.site_xpos[self.tool_site]

    @property
    def tool_xmat(self) -> FloatArray:
        return self.data.site_xmat[self.tool_site].reshape(3, 3)

    @property
    def cube_pos(self) -> FloatArray:
        adr = self.cube_qpos_adr
        return self.data.qpos[adr : adr + 3]

    def set_goal_marker(self, xy: FloatArray) -> None:
        self.model.site_pos[self.goal_site, :2] = xy

    def set_target_marker(self, xy: FloatArray) -> None:
        self.model.site_pos[self.target_site, :2] = xy

    # -- forces -----------------------------------------------------------------------
    def flange_force_raw(self) -> FloatArray:
        """Flange sensor force rotated into the world frame (N), tool weight included.

        MuJoCo's force sensor reports the force the wrist exerts on the tool body
        (the site's body) in the site frame; holding the tool still it reads +m·g up.
        """
        f_site = self.data.sensordata[self.force_adr : self.force_adr + 3]
        rot = self.data.site_xmat[self.flange_site].reshape(3, 3)
        return rot @ f_site

    def zero_force_sensor(self) -> None:
        """Tare the sensor: the reading of the tool held at rest, i.e. its weight.

        Taken from the model (tool mass times gravity, constant in the world frame)
        rather than from one noisy sample, which would include whatever the arm
        was doing at that instant.
        """
        self._force_bias = -self.model.body_subtreemass[self.tool_body] * self.model.opt.gravity

    def external_force(self) -> FloatArray:
        """Bias-corrected force the environment exerts on the tool, world frame (N).

        The wrist's force on the tool balances weight, contact and inertia; with the
        weight tared off, contact pushing the tool up appears as a positive z force.
        Computes bias - R·f_site in one compiled call: it runs at the admittance rate.
        """
        out = np.empty(3)
        _bias_minus_rotated(self._force_bias, self._flange_R, self._force_site, out)
        return out

    def tool_contact_force(self) -> FloatArray:
        """World-frame contact force on the tool from the desk and the cube (N)."""
        total = np.zeros(3)
        d = self.data
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            if self.tool_geom not in (g1, g2):
                continue
            mujoco.mj_contactForce(self.model, d, i, self._contact_buf)
            # Contact frame rows are the normal and tangents; force acts on geom2
            # along +normal (normal points from geom1 to geom2).
            frame = con.frame.reshape(3, 3)
            f_world = frame.T @ self._contact_buf[:3]
            total += f_world if g2 == self.tool_geom else -f_world
        return total
