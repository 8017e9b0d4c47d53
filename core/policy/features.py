"""π_actual's input features: the observation, φ, and the task's relative vectors."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from core.control.expert import GRAVITY, ExpertConfig
from core.envs import PushEnv, WipeEnv
from core.sim.scene import CUBE_SIZE
from core.sim.tools import PUSHER_RADIUS
from core.types import FloatArray, Task, check_task

OBS_DIM: dict[Task, int] = {"wipe": 27, "push": 30}
"""Observation sizes of WipeEnv and PushEnv."""
_PUSH = ExpertConfig()
_CONTACT_OFFSET = CUBE_SIZE / 2 + PUSHER_RADIUS
_END_ZONE_INDEX = -2
"""Where `policy_features` puts Push's "touching the cube in the end zone" flag."""


def policy_features(task: str, obs: FloatArray, phi: float) -> FloatArray:
    """π_actual's input: the observation, φ, and the relative vectors the expert uses.

    The relative vectors (goal - x_0, believed desk top - x_0, cube - tool, ...)
    are functions of obs and φ only; giving them explicitly makes the regression
    easier for a small MLP without adding information.
    """
    o = np.asarray(obs, dtype=np.float64)
    dim = OBS_DIM[check_task(task)]
    if o.shape != (dim,):
        raise ValueError(f"{task} observation must have shape ({dim},), got {o.shape}")
    return np.concatenate((o, [phi], _RELATIVE[check_task(task)](o, phi)))


def at_stroke_end(task: str, features: FloatArray) -> bool:
    """Push: the state is at the end of a stroke (touching the cube in the end zone)."""
    return _HAS_STROKE_END[check_task(task)] and bool(features[_END_ZONE_INDEX] > 0.5)


def _wipe_relative(o: FloatArray, phi: float) -> FloatArray:
    s = WipeEnv.OBS
    x0, tool, goal = o[s["x0"]], o[s["tool_pos"]], o[s["goal"]]
    return np.concatenate((goal - x0[:2], [phi - x0[2], phi - tool[2]], tool - x0))


def _push_relative(o: FloatArray, phi: float) -> FloatArray:
    s = PushEnv.OBS
    x0, tool, cube, target = o[s["x0"]], o[s["tool_pos"]], o[s["cube_pos"]], o[s["target"]]
    to_target = target - cube[:2]
    dist = float(np.linalg.norm(to_target))
    u = to_target / dist if dist > 1e-6 else np.zeros(2)
    rel = tool[:2] - cube[:2]
    along = float(rel @ u)
    lateral = float(rel[0] * u[1] - rel[1] * u[0])
    # The stroke's end: P leads x_0 by the believed lag μ(m)·m·g/K and stops it at
    # target + (lag - contact offset) along the push line, then holds. Where x_0 is
    # relative to that point decides "keep pushing" vs "stop": give it explicitly.
    mu = _PUSH.effective_friction(phi)
    lag = mu * phi * GRAVITY / _PUSH.push_stiffness
    stroke_end = lag - _CONTACT_OFFSET
    rel_tc = cube[:2] - tool[:2]
    r = float(np.linalg.norm(rel_tc))
    up = rel_tc / r if r > 1e-6 else np.zeros(2)
    ahead = float((target - cube[:2]) @ up)
    off_line = float((target - tool[:2]) @ np.array([-up[1], up[0]]))
    past_up = float((x0[:2] - target) @ up) - stroke_end
    past_u = float((x0[:2] - target) @ u) - stroke_end
    end_up = target + up * stroke_end - x0[:2]
    end_u = target + u * stroke_end - x0[:2]
    touching = abs(r - _CONTACT_OFFSET) < 0.012
    in_end_zone = touching and ahead < _PUSH.push_end_zone and abs(off_line) < 0.02
    return np.concatenate(
        (
            to_target,
            u,
            [dist, along, lateral],
            rel,
            cube[:2] - x0[:2],
            target - x0[:2],
            tool - x0,
            [tool[2] - cube[2]],
            up,
            [r - _CONTACT_OFFSET, ahead, off_line, lag, past_up, past_u],
            end_up,
            end_u,
            [float(in_end_zone), float(in_end_zone and past_up >= -0.002)],
        )
    )


_RELATIVE: dict[Task, Callable[[FloatArray, float], FloatArray]] = {
    "wipe": _wipe_relative,
    "push": _push_relative,
}
_HAS_STROKE_END: dict[Task, bool] = {"wipe": False, "push": True}
