"""Simulation benchmark: raw mj_step against the full control stack, same scene, same run.

The stack slides the sponge back and forth while pressing it 2 cm into the desk
(admittance + IK at 100 Hz, SPD at 500 Hz). For the raw figure the same stretch is
replayed from the same state with plain mj_step and the torques the stack applied, so
both loops simulate the identical contact-rich trajectory and the ratio isolates what
the controllers cost. Raw and stack alternate in short chunks so machine noise hits
both alike; the figures are medians over repeats.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from typing import Any

import mujoco
import numpy as np

from core.control.stack import ControlStack
from core.envs import wipe_stack_config
from core.sim.scene import Scene

PRESS_DEPTH = 0.02


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats of each loop")
    parser.add_argument("--ticks", type=int, default=200, help="policy ticks per repeat")


def _pressing_stack() -> ControlStack:
    scene = Scene("wipe")
    stack = ControlStack(scene, wipe_stack_config())
    h = scene.desk_height
    stack.settle_to(np.array([0.40, 0.0, h + 0.005]))
    for _ in range(40):  # press and settle
        stack.tick(np.array([0.40, 0.0, h - PRESS_DEPTH]))
    return stack


Snapshot = tuple[np.ndarray, ...]


def _snapshot(stack: ControlStack) -> Snapshot:
    d = stack.scene.data
    adm = stack.admittance
    return (
        d.qpos.copy(),
        d.qvel.copy(),
        d.ctrl.copy(),
        d.qacc_warmstart.copy(),
        stack.q_target.copy(),
        stack.x0.copy(),
        adm.offset.copy(),
        adm.offset_vel.copy(),
        np.array([d.time]),
    )


def _restore(stack: ControlStack, snap: Snapshot) -> None:
    d = stack.scene.data
    adm = stack.admittance
    d.qpos[:], d.qvel[:], d.ctrl[:], d.qacc_warmstart[:] = snap[:4]
    stack.q_target[:], stack.x0[:], adm.offset[:], adm.offset_vel[:] = snap[4:8]
    d.time = float(snap[8][0])
    mujoco.mj_forward(stack.scene.model, d)


def run(args: argparse.Namespace) -> dict[str, Any]:
    stack = _pressing_stack()
    scene = stack.scene
    m, d = scene.model, scene.data
    h = scene.desk_height
    steps_per_tick = stack.steps_per_tick
    chunk = 20  # ticks; raw and stack alternate chunk by chunk within each repeat
    n_chunks = max(1, args.ticks // chunk)
    n_steps = n_chunks * chunk * steps_per_tick
    step = mujoco.mj_step
    raw_rates, stack_rates, ratios, raw_contacts = [], [], [], []
    ctrl_log = np.zeros((chunk * steps_per_tick, m.nu))
    replay_error = 0.0
    for _ in range(args.repeats):
        t_stack = t_raw = 0.0
        contacts = 0
        k = 0
        for _c in range(n_chunks):
            start = _snapshot(stack)
            targets = []
            for _t in range(chunk):
                x = 0.40 + 0.08 * np.sin(2 * np.pi * k / 200)
                targets.append(np.array([x, 0.0, h - PRESS_DEPTH]))
                k += 1
            t0 = time.perf_counter()
            for x0 in targets:
                stack.tick(x0)
            t_stack += time.perf_counter() - t0
            end = _snapshot(stack)
            # Record the torques of that stretch (deterministic: same state, same run).
            _restore(stack, start)
            for i, x0 in enumerate(targets):
                stack.tick(x0, ctrl_log=ctrl_log[i * steps_per_tick :])
            # Raw: replay it with plain mj_step.
            _restore(stack, start)
            t0 = time.perf_counter()
            for row in ctrl_log:
                d.ctrl[:] = row
                step(m, d)
            t_raw += time.perf_counter() - t0
            contacts += d.ncon
            replay_error = max(replay_error, float(np.abs(d.qpos - end[0]).max()))
            _restore(stack, end)
        raw_rate, stack_rate = n_steps / t_raw, n_steps / t_stack
        raw_rates.append(raw_rate)
        stack_rates.append(stack_rate)
        ratios.append(stack_rate / raw_rate)
        raw_contacts.append(contacts / n_chunks)
    decimation = stack.config.decimation
    return {
        "raw_steps_per_s": statistics.median(raw_rates),
        "stack_steps_per_s": statistics.median(stack_rates),
        "ratio": statistics.median(ratios),
        "repeats": args.repeats,
        "ticks_per_repeat": n_chunks * chunk,
        "physics_hz": round(1 / float(m.opt.timestep)),
        "admittance_ik_hz": round(1 / (float(m.opt.timestep) * decimation)),
        "policy_hz": round(1 / stack.config.policy_dt),
        "mean_raw_contacts": statistics.mean(raw_contacts),
        "replay_max_qpos_error": replay_error,
        "all_raw_steps_per_s": raw_rates,
        "all_stack_steps_per_s": stack_rates,
        "mujoco": mujoco.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
