"""What differs between the two tasks for learning: envs, φ ranges, input features.

π_actual, SI/OSI and the experiments share these helpers so that a policy, a
system-identification model and a preference clip all read the same parts of
an observation.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from core.control.expert import GRAVITY, ExpertConfig
from core.sim.envs import PushEnv, WipeEnv
from core.sim.scene import CUBE_SIZE
from core.sim.tools import PUSHER_RADIUS
from core.sysid.candidates import CandidateSet, cube_masses, desk_heights

Task = Literal["wipe", "push"]
TASKS: tuple[Task, ...] = ("wipe", "push")
FloatArray = NDArray[np.float64]
TaskEnv = WipeEnv | PushEnv
OBS_DIM: dict[Task, int] = {"wipe": 27, "push": 30}
"""Observation sizes of WipeEnv and PushEnv."""
_PUSH = ExpertConfig()
_CONTACT_OFFSET = CUBE_SIZE / 2 + PUSHER_RADIUS
_END_ZONE_INDEX = -2
"""Where `policy_features` puts Push's "touching the cube in the end zone" flag."""


def check_task(task: str) -> Task:
    """Return `task` if it is 'wipe' or 'push', else raise ValueError naming it."""
    if task == "wipe":
        return "wipe"
    if task == "push":
        return "push"
    raise ValueError(f"task must be one of {list(TASKS)}, got {task!r}")


def make_env(task: str, **kwargs: object) -> TaskEnv:
    """A fresh environment for `task` (no rendering unless asked)."""
    t = check_task(task)
    return WipeEnv(**kwargs) if t == "wipe" else PushEnv(**kwargs)


def candidates_for(task: str) -> CandidateSet:
    """The SI candidate set Φ of a task: desk heights (wipe) or cube masses (push)."""
    return desk_heights() if check_task(task) == "wipe" else cube_masses()


def phi_range(task: str) -> tuple[float, float]:
    """The continuous φ range training data is drawn from: the span of Φ."""
    values = candidates_for(task).values
    return float(values[0]), float(values[-1])


def phi_option(task: str) -> str:
    """The `reset` option naming φ for the task's env."""
    return "desk_height" if check_task(task) == "wipe" else "cube_mass"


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
    return np.concatenate((o, [phi], _relative(task, o, phi)))


def at_stroke_end(task: str, features: FloatArray) -> bool:
    """Push: the state is at the end of a stroke (touching the cube in the end zone)."""
    return check_task(task) == "push" and bool(features[_END_ZONE_INDEX] > 0.5)


def _relative(task: str, o: FloatArray, phi: float) -> FloatArray:
    if task == "wipe":
        s = WipeEnv.OBS
        x0, tool, goal = o[s["x0"]], o[s["tool_pos"]], o[s["goal"]]
        return np.concatenate((goal - x0[:2], [phi - x0[2], phi - tool[2]], tool - x0))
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
