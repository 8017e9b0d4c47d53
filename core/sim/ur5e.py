"""UR5e arm in MJCF from primitive geoms, with the MuJoCo Menagerie kinematics and inertias.

Joint axes, link offsets, masses and inertias follow Menagerie's `universal_robots_ur5e`;
visual geometry is capsules and cylinders so the model needs no mesh assets.
"""

from __future__ import annotations

import math

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)
TORQUE_LIMITS = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
"""Peak joint torques (Nm), the UR5e datasheet figures used by Menagerie."""
JOINT_SPEED_LIMIT = math.pi  # rad/s (180 deg/s) on every joint
HOME_QPOS = np.array([-math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])
"""Menagerie's home keyframe: the flange points straight down."""
LINK_MASSES = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1889)
JOINT_ARMATURE = 0.1  # rotor inertia reflected through the gearbox, as in Menagerie

_TWO_PI = 2 * math.pi


def ur5e_body_xml(tool_xml: str, base_pos: tuple[float, float, float]) -> str:
    """The arm's kinematic tree as an MJCF <body>, with `tool_xml` mounted on the flange.

    The tool body starts at the flange and carries site "flange" (z out of the tool
    plate); the F/T sensor on that site measures the wrench between tool and wrist.
    """
    bx, by, bz = base_pos
    lim = f'range="{-_TWO_PI:.5f} {_TWO_PI:.5f}"'
    elbow_lim = f'range="{-math.pi:.5f} {math.pi:.5f}"'
    return f"""
    <body name="base" pos="{bx} {by} {bz}" quat="0.70710678 0 0 0.70710678">
      <inertial mass="4.0" pos="0 0 0" diaginertia="0.00443333156 0.00443333156 0.0072"/>
      <geom class="link" type="cylinder" size="0.06 0.045" pos="0 0 0.045" rgba="0.3 0.3 0.33 1"/>
      <body name="shoulder_link" pos="0 0 0.163">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan" axis="0 0 1" {lim}/>
        <geom class="link" type="cylinder" size="0.06 0.07" pos="0 0 0" rgba="0.45 0.6 0.8 1"/>
        <body name="upper_arm_link" pos="0 0.138 0" quat="1 0 1 0">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift" axis="0 1 0" {lim}/>
          <geom class="link" type="cylinder" size="0.06 0.065" quat="1 1 0 0"
                rgba="0.45 0.6 0.8 1"/>
          <geom class="link" type="capsule" size="0.05" fromto="0 0 0.05 0 0 0.425"
                rgba="0.82 0.82 0.85 1"/>
          <body name="forearm_link" pos="0 -0.131 0.425">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow" axis="0 1 0" {elbow_lim}/>
            <geom class="link" type="cylinder" size="0.05 0.06" quat="1 1 0 0"
                  rgba="0.45 0.6 0.8 1"/>
            <geom class="link" type="capsule" size="0.038" fromto="0 0 0.05 0 0 0.392"
                  rgba="0.82 0.82 0.85 1"/>
            <body name="wrist_1_link" pos="0 0 0.392" quat="1 0 1 0">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1" axis="0 1 0" {lim}/>
              <geom class="link" type="cylinder" size="0.04 0.06" pos="0 0.07 0" quat="1 1 0 0"
                    rgba="0.45 0.6 0.8 1"/>
              <body name="wrist_2_link" pos="0 0.127 0">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2" axis="0 0 1" {lim}/>
                <geom class="link" type="cylinder" size="0.04 0.05" pos="0 0 0.06"
                      rgba="0.45 0.6 0.8 1"/>
                <body name="wrist_3_link" pos="0 0 0.1">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="1 0 0 1"
                            diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3" axis="0 1 0" {lim}/>
                  <geom class="link" type="cylinder" size="0.04 0.04" pos="0 0.06 0"
                        quat="1 1 0 0" rgba="0.3 0.3 0.33 1"/>
                  <body name="tool" pos="0 0.1 0" quat="-1 1 0 0">
                    <site name="flange" pos="0 0 0" size="0.01"/>
                    {tool_xml}
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""


def ur5e_actuator_xml() -> str:
    """Torque motors, one per joint, limited to the UR5e's peak torques."""
    rows = []
    for name, limit in zip(JOINT_NAMES, TORQUE_LIMITS, strict=True):
        rows.append(
            f'<motor name="{name}" joint="{name}" ctrlrange="{-limit} {limit}" '
            f'forcerange="{-limit} {limit}"/>'
        )
    return "\n      ".join(rows)


def ur5e_sensor_xml() -> str:
    """Force/torque sensor at the flange: what a wrist F/T sensor would read."""
    return (
        '<force name="flange_force" site="flange"/>\n'
        '      <torque name="flange_torque" site="flange"/>'
    )
