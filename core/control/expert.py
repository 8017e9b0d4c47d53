"""The position-controlled expert system P (Fig 2): scripted trajectories that know φ.

The expert writes the next trajectory point x_0 at the policy rate, as a velocity
command, from what it observes plus the true parameter. It is what π_actual imitates
(Alg 3), so it is a function of the current state only: no hidden phase variables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.sim.scene import CUBE_SIZE
from core.sim.tools import PUSHER_RADIUS
from core.types import FloatArray

GRAVITY = 9.81


@dataclass(frozen=True)
class ExpertConfig:
    """Speeds and offsets of the scripted expert."""

    max_speed: float = 0.15
    """Cartesian speed limit of x_0 (m/s)."""
    approach_gain: float = 4.0
    """Proportional gain near the goal (1/s): speed = min(max_speed, gain · distance)."""
    press_depth: float = 0.02
    """Wipe: how far below the desk top x_0 runs (m); admittance turns it into ~K_d·depth."""
    push_height: float = 0.02
    """Push: tool-tip height above the desk while pushing (m), below the cube's centre."""
    clearance: float = 0.08
    """Push: tool-tip height above the desk while repositioning (m)."""
    push_stiffness: float = 40.0
    """Push: the admittance stiffness in xy (N/m), for the expert's lag compensation.
    Soft, so that the lag μ·m·g/K (~10 cm per kg) makes a wrong believed mass visible."""
    push_friction: float = 0.41
    push_friction_drop: float = 0.1
    """Push: the lag compensation assumes an effective friction coefficient
    μ(m) = push_friction - push_friction_drop · (1 - m / 1 kg)², calibrated so that P
    with the true mass stops the cube on the target (median along-push error within
    ~2 mm for 0.1-1 kg, 16 layouts each). The nominal μ is CUBE_FRICTION, but the cube
    comes to rest with the pusher still pressing below the sliding friction; light
    cubes stop relatively earlier, and above ~0.7 kg the effective μ saturates."""

    def effective_friction(self, cube_mass: float) -> float:
        """μ(m) of the lag compensation μ(m)·m·g/K (see `push_friction`)."""
        return self.push_friction - self.push_friction_drop * (1.0 - cube_mass) ** 2

    steer_gain: float = 12.0
    """Push: gain (1/s) of the sideways correction back onto the cube-target line."""
    steer_max: float = 0.1
    """Push: the sideways correction's speed limit (m/s)."""
    push_end_zone: float = 0.03
    """Push: once the target is this close ahead of the cube, the stroke follows the
    tool → cube line (which does not flip if the cube passes the target) and x_0 stops
    at the stroke's end point: the pusher stays, the cube stays where it stopped."""


def _toward(x0: FloatArray, target: FloatArray, cfg: ExpertConfig) -> FloatArray:
    delta = target - x0
    dist = float(np.linalg.norm(delta))
    if dist < 1e-9:
        return np.zeros(3)
    speed = min(cfg.max_speed, cfg.approach_gain * dist)
    return np.asarray(delta / dist * speed)


def wipe_expert_velocity(
    x0: FloatArray, goal_xy: FloatArray, desk_height: float, cfg: ExpertConfig
) -> FloatArray:
    """Slide x_0 to the goal at press depth below the (true) desk top.

    Height is servoed on its own, faster than the slide, so the sponge reaches its
    pressing depth within a few ticks wherever the goal is.
    """
    v = _toward(x0, np.array([goal_xy[0], goal_xy[1], x0[2]]), cfg)
    dz = desk_height - cfg.press_depth - x0[2]
    v[2] = float(np.clip(cfg.approach_gain * 2 * dz, -cfg.max_speed, cfg.max_speed))
    return v


def push_expert_velocity(
    x0: FloatArray,
    tool_pos: FloatArray,
    cube_pos: FloatArray,
    target_xy: FloatArray,
    desk_height: float,
    cube_mass: float,
    cfg: ExpertConfig,
) -> FloatArray:
    """Get behind the cube, lower, and push it along the line to the target.

    The xy admittance lets the pusher lag the cube's friction μ·m·g by μ·m·g/K, so
    the expert (which knows m) leads x_0 by that much: a wrong mass leaves the cube
    short of or past the target. That is what makes the mass observable in clips.
    """
    to_target = target_xy - cube_pos[:2]
    dist = float(np.linalg.norm(to_target))
    if dist < 1e-6:
        return _toward(x0, np.array([x0[0], x0[1], desk_height + cfg.clearance]), cfg)
    u = to_target / dist
    normal = np.array([-u[1], u[0]])
    contact_offset = CUBE_SIZE / 2 + PUSHER_RADIUS
    behind = cube_pos[:2] - u * (contact_offset + 0.015)
    rel = tool_pos[:2] - cube_pos[:2]
    along = float(rel @ u)
    signed_lateral = float(rel @ normal)
    lateral = abs(signed_lateral)
    low = desk_height + cfg.push_height
    high = desk_height + cfg.clearance
    # Touching the cube's back face: tolerate a larger sideways offset and steer it out,
    # rather than lifting off and starting over every time the cube turns a little.
    touching = -contact_offset - 0.01 < along < -contact_offset + 0.01
    aligned = along < -contact_offset + 0.01 and (
        lateral < 0.012 or (touching and lateral < CUBE_SIZE / 2 - 0.005)
    )
    lowered = tool_pos[2] < low + 0.015
    mu = cfg.effective_friction(cube_mass)
    lag = mu * cube_mass * GRAVITY / cfg.push_stiffness
    # Where x_0 ends a stroke, along the push line past the target: the tool lags it by
    # the true μ·m·g/K, so the cube stops at target + (believed - true lag).
    stroke_end = lag - contact_offset
    rel_tc = cube_pos[:2] - tool_pos[:2]
    r = float(np.linalg.norm(rel_tc))
    if lowered and r > 1e-6 and abs(r - contact_offset) < 0.012:
        # Touching the cube: near the end of a stroke follow the push line (tool → cube),
        # which, unlike cube → target, does not flip when the cube passes the target.
        up = rel_tc / r
        ahead = float((target_xy - cube_pos[:2]) @ up)
        off_line = abs(float((target_xy - tool_pos[:2]) @ np.array([-up[1], up[0]])))
        if ahead < cfg.push_end_zone and off_line < 0.02:
            s = float((x0[:2] - target_xy) @ up)
            if s >= stroke_end - 0.002:
                return np.zeros(3)  # stroke done: the pusher stops
            final = target_xy + up * stroke_end
            v = _toward(x0, np.array([final[0], final[1], low]), cfg)
            speed = float(np.linalg.norm(v))
            return v if speed <= cfg.max_speed else v * (cfg.max_speed / speed)
    if aligned and lowered:
        final = target_xy + u * stroke_end
        v = _toward(x0, np.array([final[0], final[1], low]), cfg)
        # Steer back onto the cube-target line through the cube's centre.
        v[:2] -= normal * float(
            np.clip(cfg.steer_gain * signed_lateral, -cfg.steer_max, cfg.steer_max)
        )
        speed = float(np.linalg.norm(v))
        return v if speed <= cfg.max_speed else v * (cfg.max_speed / speed)
    near_behind = float(np.linalg.norm(tool_pos[:2] - behind)) < 0.01
    if near_behind or (aligned and tool_pos[2] < high + 0.01):
        return _toward(x0, np.array([behind[0], behind[1], low]), cfg)
    if tool_pos[2] < high - 0.01:
        # Too low to travel: rise first, so the pusher never sweeps into the cube.
        return _toward(x0, np.array([x0[0], x0[1], high]), cfg)
    return _toward(x0, np.array([behind[0], behind[1], high]), cfg)
