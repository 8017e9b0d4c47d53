"""End effectors mounted on the flange: a soft wiping sponge and a rigid pusher.

Each tool body's local z axis points out of the flange; site "tool_tip" marks the
working point (the sponge's bottom face, the pusher's tip) that the controllers track.
"""

from __future__ import annotations

from dataclasses import dataclass

SPONGE_SIZE = (0.12, 0.05, 0.03)
"""Sponge extents (m), as in robosuite's Wipe task."""
SPONGE_MASS = 0.3
PUSHER_RADIUS = 0.012
PUSHER_LENGTH = 0.12
PUSHER_MASS = 0.2
TOOL_MOUNT_LENGTH = 0.02
"""Length of the adapter plate between flange and tool (m)."""


@dataclass(frozen=True)
class ToolSpec:
    """A tool's MJCF and the offset of its tip along the flange z axis."""

    name: str
    xml: str
    tip_offset: float
    """Distance from the flange to the tool tip (m)."""


def sponge() -> ToolSpec:
    sx, sy, sz = (s / 2 for s in SPONGE_SIZE)
    mount = TOOL_MOUNT_LENGTH
    tip = mount + 2 * sz
    # Soft contact. The impedance ramps from 0.01 at first touch to 0.95 at 10 mm
    # of compression, so force builds with compression like a spring (~2.5 mm at
    # 10 N) instead of jumping to whatever the stiff arm pushes with; MuJoCo's
    # default (0.9 at first touch) made the sponge chatter at ~25 Hz while sliding.
    # solmix lets the sponge's softness, not the desk's stiffness, set the pair.
    xml = f"""
      <geom name="tool_mount" class="link" type="cylinder" size="0.035 {mount / 2}"
            pos="0 0 {mount / 2}" rgba="0.25 0.25 0.27 1" mass="0.05"/>
      <geom name="sponge" type="box" size="{sx} {sy} {sz}" pos="0 0 {mount + sz}"
            mass="{SPONGE_MASS}" rgba="0.95 0.85 0.2 1" friction="0.4 0.005 0.0001"
            solref="0.02 1" solimp="0.01 0.95 0.01" solmix="1000" contype="1" conaffinity="1"
            condim="3"/>
      <site name="tool_tip" pos="0 0 {tip}" size="0.005" rgba="1 0 0 1"/>"""
    return ToolSpec("sponge", xml, tip)


def pusher() -> ToolSpec:
    mount = TOOL_MOUNT_LENGTH
    half = PUSHER_LENGTH / 2
    tip = mount + PUSHER_LENGTH
    xml = f"""
      <geom name="tool_mount" class="link" type="cylinder" size="0.035 {mount / 2}"
            pos="0 0 {mount / 2}" rgba="0.25 0.25 0.27 1" mass="0.05"/>
      <geom name="pusher" type="capsule" size="{PUSHER_RADIUS} {half - PUSHER_RADIUS}"
            pos="0 0 {mount + half}" mass="{PUSHER_MASS}" rgba="0.2 0.5 0.9 1"
            friction="0.3 0.005 0.0001" contype="1" conaffinity="1" condim="3"/>
      <site name="tool_tip" pos="0 0 {tip}" size="0.005" rgba="1 0 0 1"/>"""
    return ToolSpec("pusher", xml, tip)
