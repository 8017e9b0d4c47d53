"""Simulation and rendering for the workers (never called from a request handler).

Feedback steps run `core.planner.abstract_env.AbstractEnv`; the complete simulation
state after each step (MuJoCo's mj_getState, the control stack's integrators and
the grid world) is serialised with `snapshot`, so any worker can `restore` it and
continue, and so one live env can branch into the four possible next moves.
Preference clips run the controller believing each shown candidate φ_i in the
session's true environment, all from the same seeded start state.
"""

from __future__ import annotations

import importlib
import io
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from core.humans.outcomes import ClipOutcome
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import Cell, GridSpec, Move
from core.policy.controller import ExpertController, LowLevelController
from core.policy.tasks import TaskEnv, make_env, phi_option
from core.render.decor import GridDecor
from core.render.renderer import SERVER_FPS, SERVER_PRESET, ClipRenderer
from core.sim.envs import WipeEnv
from core.sim.params import DESK_HEIGHT_DEFAULT
from core.sysid.slices import make_slices, slice_state

FloatArray = NDArray[np.float64]
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
WALL_BUMP_S = 0.5
"""A wall bump runs no ticks; its clip holds the still arm for half a second."""


def server_renderer(clip_dir: Path | str, width: int, height: int) -> ClipRenderer:
    """The render worker's ClipRenderer: 10 fps (a frame every second 20 Hz tick, still
    real time), x264 `ultrafast` on one thread, a plain floor (no texture sampling);
    each measured in docs/server.md."""
    return ClipRenderer(
        clip_dir,
        width,
        height,
        fps=SERVER_FPS,
        preset=SERVER_PRESET,
        tune=None,
        threads=1,
        textures=False,
    )


def load_controller(task: str, models_dir: Path | None) -> tuple[LowLevelController, str]:
    """π_actual if a checkpoint loads, else the expert P; returns (controller, label)."""
    try:
        module = importlib.import_module("core.policy")
        load = getattr(module, "load_controller", None)
        if load is None:
            load = importlib.import_module("core.policy.learned").load_controller
        controller: LowLevelController = load(task, models_dir)
    except (ImportError, AttributeError, FileNotFoundError, ValueError) as err:
        return ExpertController(), f"expert (pi_actual unavailable: {type(err).__name__})"
    return controller, "pi_actual"


# -- snapshots ----------------------------------------------------------------------------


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
        env_steps=np.array([env._steps], dtype=np.int64),
    )
    return buf.getvalue()


_DECODED_MAX = 16
_decoded: OrderedDict[bytes, dict[str, NDArray[Any]]] = OrderedDict()
_decoded_lock = threading.Lock()


def _decode_snapshot(blob: bytes) -> dict[str, NDArray[Any]]:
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
    z = _decode_snapshot(blob)
    env, stack, world = aenv.env, aenv.env.stack, aenv.world
    scene = env.scene
    height = float(z["desk_height"][0])
    if abs(scene.desk_height - height) > 1e-12:
        scene.set_desk_height(height)
    mujoco.mj_setState(scene.model, scene.data, z["physics"], _STATE_SPEC)
    mujoco.mj_forward(scene.model, scene.data)
    scene.zero_force_sensor()
    stack.q_target[:] = z["q_target"]
    stack.x0[:] = z["x0"]
    stack.x_des[:] = z["x_des"]
    stack.admittance.offset[:] = z["offset"]
    stack.admittance.offset_vel[:] = z["offset_vel"]
    env.goal = np.array(z["goal"], dtype=float)
    scene.set_goal_marker(env.goal)
    env._steps = int(z["env_steps"][0])
    aenv.obs = np.array(z["obs"], dtype=float)
    r, c, wiped, steps, revisits, bumps = (int(v) for v in z["grid"])
    world.cell, world.wiped, world.steps = (r, c), wiped, steps
    world.revisits, world.wall_bumps = revisits, bumps


def wiped_cells(spec: GridSpec, mask: int) -> list[Cell]:
    return [
        (r, c) for r in range(spec.rows) for c in range(spec.cols) if mask >> spec.index(r, c) & 1
    ]


# -- feedback steps -----------------------------------------------------------------------


@dataclass(frozen=True)
class FeedbackGrid:
    """The grid of a feedback study."""

    rows: int
    cols: int
    episode_steps: int
    desk_height: float = DESK_HEIGHT_DEFAULT


@dataclass
class BranchResult:
    """One rendered planner step: its clip, what happened, and the state after it."""

    clip_path: Path
    clip_key: str
    frames: int
    fps: int
    width: int
    height: int
    row: dict[str, Any]
    """AbstractStep.to_row() plus the grid view (before/after) and the hidden outcome."""
    post_state: bytes
    render_s: float


class FeedbackSimulator:
    """One live AbstractEnv per grid config, restored from snapshots per request."""

    def __init__(self, renderer: ClipRenderer, controller: LowLevelController) -> None:
        self.renderer = renderer
        self.controller = controller
        self._envs: dict[FeedbackGrid, AbstractEnv] = {}

    def env_for(self, grid: FeedbackGrid) -> AbstractEnv:
        aenv = self._envs.get(grid)
        if aenv is None:
            cfg = AbstractEnvConfig(
                rows=grid.rows,
                cols=grid.cols,
                max_steps=grid.episode_steps,
                desk_height=grid.desk_height,
            )
            aenv = AbstractEnv(self.controller, cfg)
            self._envs[grid] = aenv
        return aenv

    def initial_state(self, grid: FeedbackGrid, seed: int) -> bytes:
        """A fresh episode (sponge pressed onto the start cell) as a snapshot."""
        aenv = self.env_for(grid)
        aenv.reset(seed=seed)
        return snapshot(aenv)

    def grid_state(self, grid: FeedbackGrid, state: bytes) -> dict[str, Any]:
        """The abstract state of a snapshot: state index, cell, wiped cells, done."""
        aenv = self.env_for(grid)
        restore(aenv, state)
        w = aenv.world
        return {
            "state": w.state_index(),
            "cell": list(w.cell),
            "wiped": [list(c) for c in wiped_cells(aenv.spec, w.wiped)],
            "done": w.done,
            "coverage": w.n_wiped / aenv.spec.n_cells,
        }

    def render_branch(self, grid: FeedbackGrid, state: bytes, move: int) -> BranchResult:
        """Restore `state`, run planner step `move` recording one frame per tick, encode."""
        t0 = time.perf_counter()
        aenv = self.env_for(grid)
        restore(aenv, state)
        spec, world, scene = aenv.spec, aenv.world, aenv.env.scene
        before_cell = world.cell
        before_wiped = wiped_cells(spec, world.wiped)
        goal_cell = world.target(Move(move))
        decor = GridDecor(spec, frozenset(before_wiped), before_cell, goal_cell)
        nominal = float(aenv.env.stack.config.admittance.stiffness[2]) * aenv.env.expert.press_depth
        r = self.renderer
        stride = r.tick_stride()
        with r.writer() as writer:
            writer.append(r.frame(scene, grid=decor, nominal_force=nominal))
            if goal_cell == before_cell:
                step = aenv.step(Move(move))
                still = r.frame(scene, grid=decor, nominal_force=nominal)  # nothing moves
                for _ in range(max(1, round(WALL_BUMP_S * r.fps)) - 1):
                    writer.append(still)
            else:
                # Drive like AbstractEnv.step does, but film every `stride`-th tick.
                original = aenv.env.step
                ticks = [0]

                def step_and_render(action: Any) -> Any:
                    out = original(action)
                    ticks[0] += 1
                    if ticks[0] % stride == 0:
                        writer.append(r.frame(scene, grid=decor, nominal_force=nominal))
                    return out

                aenv.env.step = step_and_render  # type: ignore[method-assign]
                try:
                    step = aenv.step(Move(move))
                finally:
                    del aenv.env.step
                if ticks[0] % stride:  # always show where the step ended
                    writer.append(r.frame(scene, grid=decor, nominal_force=nominal))
            clip = writer.finish()
        tr = step.transition
        row = step.to_row()
        row.update(
            move_name=Move(move).name.lower(),
            before={"cell": list(before_cell), "wiped": [list(c) for c in before_wiped]},
            after={
                "cell": list(tr.cell),
                "wiped": [list(c) for c in wiped_cells(spec, world.wiped)],
                "coverage": world.n_wiped / spec.n_cells,
            },
            episode_metrics=aenv.world.metrics().__dict__ if tr.done else None,
        )
        return BranchResult(
            clip.path,
            clip.key,
            clip.n_frames,
            clip.fps,
            clip.width,
            clip.height,
            row,
            snapshot(aenv),
            time.perf_counter() - t0,
        )


# -- preference clips ---------------------------------------------------------------------


@dataclass
class PreferenceClip:
    clip_path: Path
    clip_key: str
    frames: int
    fps: int
    width: int
    height: int
    outcome: dict[str, Any]
    """ClipOutcome fields (hidden: what a simulated teacher judges)."""
    slices: FloatArray


def _outcome_dict(o: ClipOutcome) -> dict[str, Any]:
    return {
        "task": o.task,
        "contact_in_band_fraction": o.contact_in_band_fraction,
        "final_distance": o.final_distance,
        "frame_scores": list(o.frame_scores) if o.frame_scores is not None else None,
        "force_deviation": o.force_deviation,
    }


def outcome_from_dict(d: dict[str, Any]) -> ClipOutcome:
    fs = d.get("frame_scores")
    return ClipOutcome(
        d["task"],
        contact_in_band_fraction=d.get("contact_in_band_fraction"),
        final_distance=d.get("final_distance"),
        frame_scores=tuple(fs) if fs is not None else None,
        force_deviation=d.get("force_deviation"),
    )


class PreferenceSimulator:
    """Rolls out and renders preference clips; one env per task, kept alive."""

    def __init__(self, renderer: ClipRenderer | None, controller_for: Any) -> None:
        self.renderer = renderer
        self.controller_for = controller_for
        self._envs: dict[str, TaskEnv] = {}

    def warm_up(self, tasks: tuple[str, ...] = ("wipe", "push")) -> None:
        """Build each task's env, controller, GL context and encoder once (a short clip),
        so a worker's first real query does not pay ~1-2 s of cold start."""
        from core.policy.tasks import candidates_for

        for task in tasks:
            values = candidates_for(task).values
            phi = float(values[len(values) // 2])
            self.rollout(task, phi, phi, 0, 5, render=self.renderer is not None)

    def env_for(self, task: str) -> TaskEnv:
        env = self._envs.get(task)
        if env is None:
            env = make_env(task)
            self._envs[task] = env
        return env

    def rollout(
        self,
        task: str,
        true_phi: float,
        belief: float,
        seed: int,
        ticks: int | None,
        render: bool,
    ) -> PreferenceClip | FloatArray:
        """One clip (render=True) or just its slices (the probe, render=False); `ticks`
        None runs the env's whole episode (the probe, as in Fig 5's session slices)."""
        env = self.env_for(task)
        controller: LowLevelController = self.controller_for(task)
        obs, info = env.reset(seed=seed, options={phi_option(task): true_phi})
        states, actions, frames_scores = [], [], []
        in_band = dev = 0.0
        count = 0
        nominal = 0.0
        if task == "wipe":
            nominal = float(env.stack.config.admittance.stiffness[2]) * env.expert.press_depth
        r = self.renderer
        writer = r.writer() if (render and r is not None) else None
        stride = r.tick_stride() if r is not None else 1
        goal = (float(env.goal[0]), float(env.goal[1])) if isinstance(env, WipeEnv) else None
        try:
            if writer is not None and r is not None:
                writer.append(r.frame(env.scene, goal_xy=goal, nominal_force=nominal or None))
            n_ticks = ticks or env.max_steps
            for tick in range(1, n_ticks + 1):
                a = controller.action(env, obs, belief)
                states.append(slice_state(task, obs))
                actions.append(np.asarray(a, dtype=np.float64))
                obs, _, terminated, truncated, info = env.step(a)
                count += 1
                if task == "wipe":
                    in_band += info["in_band_fraction"]
                    dev += abs(info["contact_force"] - nominal) / nominal
                    frames_scores.append(info["in_band_fraction"])
                else:
                    frames_scores.append(-info["cube_distance"])
                last = terminated or truncated or tick == n_ticks
                if writer is not None and r is not None and (tick % stride == 0 or last):
                    writer.append(r.frame(env.scene, goal_xy=goal, nominal_force=nominal or None))
                if terminated or truncated:
                    break
            slices = make_slices(np.array(states), np.array(actions))
            if writer is None:
                return slices
            clip = writer.finish()
        finally:
            if writer is not None:
                writer.abort() if not writer._closed else None
        if task == "wipe":
            outcome = ClipOutcome(
                "wipe",
                contact_in_band_fraction=min(1.0, in_band / count),
                force_deviation=dev / count,
                frame_scores=tuple(f / count for f in frames_scores),
            )
        else:
            outcome = ClipOutcome(
                "push",
                final_distance=float(info["cube_distance"]),
                frame_scores=tuple(frames_scores),
            )
        return PreferenceClip(
            clip.path,
            clip.key,
            clip.n_frames,
            clip.fps,
            clip.width,
            clip.height,
            _outcome_dict(outcome),
            slices,
        )


_local = threading.local()


def npy_bytes(a: FloatArray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(a, dtype=np.float64))
    return buf.getvalue()


def npy_load(b: bytes) -> FloatArray:
    out: FloatArray = np.load(io.BytesIO(b))
    return out
