"""A feedback episode's complete state as bytes: save it after a step, resume anywhere.

`snapshot` records MuJoCo's integration state (mj_getState), the control stack's
integrators and the grid world, so any worker process can `restore` it and continue
exactly, and one live env can branch into each possible next move.
"""

from __future__ import annotations

import io
import threading
from collections import OrderedDict
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from core.planner.abstract_env import AbstractEnv

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


def snapshot(aenv: AbstractEnv) -> bytes:
    """Everything needed to continue `aenv` exactly: physics, stack integrators, grid."""
    env, stack, world = aenv.env, aenv.env.stack, aenv.world
    m, d = env.scene.model, env.scene.data
    state = np.empty(mujoco.mj_stateSize(m, _STATE_SPEC))
    mujoco.mj_getState(m, d, state, _STATE_SPEC)
    buf = io.BytesIO()
    np.savez(
        buf,
        physics=state,
        q_target=stack.q_target,
        x0=stack.x0,
        x_des=stack.x_des,
        offset=stack.admittance.offset,
        offset_vel=stack.admittance.offset_vel,
        goal=env.goal,
        obs=aenv.obs,
        desk_height=np.array([env.scene.desk_height]),
        grid=np.array(
            [
                world.cell[0],
                world.cell[1],
                world.wiped,
                world.steps,
                world.revisits,
                world.wall_bumps,
            ],
            dtype=np.int64,
        ),
        env_steps=np.array([env.steps], dtype=np.int64),
    )
    return buf.getvalue()


_DECODED_MAX = 16
_decoded: OrderedDict[bytes, dict[str, NDArray[Any]]] = OrderedDict()
_decoded_lock = threading.Lock()


def _decode(blob: bytes) -> dict[str, NDArray[Any]]:
    """The arrays of a snapshot, parsed once: a feedback query restores the same state
    for each of its branches, and unzipping the npz costs more than applying it."""
    with _decoded_lock:
        hit = _decoded.get(blob)
        if hit is not None:
            _decoded.move_to_end(blob)
            return hit
    with np.load(io.BytesIO(blob)) as z:
        arrays = {k: z[k] for k in z.files}
    for a in arrays.values():
        a.setflags(write=False)  # shared between restores: never written
    with _decoded_lock:
        _decoded[blob] = arrays
        while len(_decoded) > _DECODED_MAX:
            _decoded.popitem(last=False)
    return arrays


def restore(aenv: AbstractEnv, blob: bytes) -> None:
    """Put `aenv` back into the state `snapshot` recorded (in place; views stay valid)."""
    z = _decode(blob)
    env, stack, world = aenv.env, aenv.env.stack, aenv.world
    scene = env.scene
    height = float(z["desk_height"][0])
    if abs(scene.desk_height - height) > 1e-12:
        scene.set_desk_height(height)
    mujoco.mj_setState(scene.model, scene.data, z["physics"], _STATE_SPEC)
    env.goal = np.array(z["goal"], dtype=float)
    scene.set_goal_marker(env.goal)  # before mj_forward, which places the marker's site
    mujoco.mj_forward(scene.model, scene.data)
    scene.zero_force_sensor()
    stack.q_target[:] = z["q_target"]
    stack.x0[:] = z["x0"]
    stack.x_des[:] = z["x_des"]
    stack.admittance.offset[:] = z["offset"]
    stack.admittance.offset_vel[:] = z["offset_vel"]
    env.steps = int(z["env_steps"][0])
    aenv.obs = np.array(z["obs"], dtype=float)
    r, c, wiped, steps, revisits, bumps = (int(v) for v in z["grid"])
    world.cell, world.wiped, world.steps = (r, c), wiped, steps
    world.revisits, world.wall_bumps = revisits, bumps
