"""Clip builders: a grid-world feedback step, and N preference clips of one start state.

Both take the low-level controller as a callable, so the server and the experiments
plug in the expert P or the learned π_actual alike (`controller_act` adapts any
`LowLevelController`). Each returns the clip(s) with what happened in them, from the
same ticks that were filmed: one frame before the first tick, then one per 20 Hz tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.humans.outcomes import ClipOutcome
from core.planner.grid import Cell, GridSpec
from core.policy.controller import LowLevelController, TaskEnv
from core.render.camera import CameraLike
from core.render.decor import GridDecor
from core.render.encode import Clip, ClipWriter, SpecKey
from core.render.renderer import ClipRenderer
from core.sim.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE, WIPE_GOAL_TOLERANCE, WipeEnv

Obs = NDArray[np.float64]
Action = NDArray[Any]
StepAct = Callable[[WipeEnv, Obs], Action]
"""Feedback steps: the controller with its φ already bound, `act(env, obs) -> action`."""
PhiAct = Callable[[TaskEnv, Obs, float], Action]
"""Preference clips: the controller conditioned on a candidate, `act(env, obs, phi)`."""
ResetFn = Callable[[], tuple[TaskEnv, Obs]]
"""Returns an env reset to the query's start state (same seed and options every call)."""

DEFAULT_STEP_TICKS = 60
"""Timeout of a feedback step (3 s at 20 Hz), as AbstractEnvConfig.max_ticks_per_step."""
DEFAULT_CLIP_TICKS = 60
"""Length of a preference clip in ticks (3 s) unless the episode ends first."""
MIN_CANDIDATES = 2
DEFAULT_HOLD_FRAMES = 6
"""A feedback-step clip holds its last frame this long (0.3 s at 20 fps)."""


def controller_act(controller: LowLevelController) -> PhiAct:
    """`LowLevelController.action` as a PhiAct."""
    return controller.action


def bind_phi(act: PhiAct, phi: float) -> StepAct:
    """A PhiAct with φ fixed, for `render_feedback_step`."""

    def step_act(env: WipeEnv, obs: Obs) -> Action:
        return act(env, obs, phi)

    return step_act


def reset_to(env: TaskEnv, seed: int | None, options: dict[str, Any] | None = None) -> ResetFn:
    """A ResetFn that resets the one `env` (so its renderer is reused) to a fixed state."""

    def reset() -> tuple[TaskEnv, Obs]:
        obs, _ = env.reset(seed=seed, options=dict(options or {}))
        return env, obs

    return reset


def nominal_press_force(env: TaskEnv) -> float | None:
    """The wipe expert's intended press, K_z · press depth (N): the force bar's mark."""
    if env.task != "wipe":
        return None
    k = float(env.stack.config.admittance.stiffness[2])
    return k * env.expert.press_depth if math.isfinite(k) else None


def _check_ticks(name: str, ticks: int) -> int:
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
        raise ValueError(f"{name}={ticks!r} must be an int >= 1")
    return ticks


# -- feedback steps -----------------------------------------------------------------------
@dataclass(frozen=True)
class FeedbackStepOutcome:
    """What the filmed planner step did on the desk."""

    reached: bool
    """The tool tip came within the tolerance of the target cell's centre in time."""
    ticks: int
    tool_xy: tuple[float, float]
    cell: Cell
    """The cell under the tool at the end (the grid resyncs to it after a miss)."""
    target: Cell
    contact_forces: tuple[float, ...]
    """Mean normal force of each tick (N)."""
    max_contact_force: float

    @property
    def mean_contact_force(self) -> float:
        f = self.contact_forces
        return sum(f) / len(f) if f else 0.0

    @property
    def in_band_fraction(self) -> float:
        """Fraction of ticks whose mean force lies in [1 N, 60 N]."""
        f = self.contact_forces
        if not f:
            return 1.0
        return sum(CONTACT_MIN_FORCE <= v <= SAFE_MAX_FORCE for v in f) / len(f)


@dataclass(frozen=True)
class FeedbackStepClip:
    clip: Clip
    outcome: FeedbackStepOutcome
    obs: Obs
    """The env's observation after the step: hand it to the next step."""


def _set_goal(env: WipeEnv, obs: Obs, xy: tuple[float, float]) -> Obs:
    goal = np.array(xy, dtype=float)
    env.goal = goal
    env.scene.set_goal_marker(goal)
    out = np.array(obs, dtype=float, copy=True)
    out[WipeEnv.OBS["goal"]] = goal  # the controller sees the new g at once
    return out


def render_feedback_step(
    renderer: ClipRenderer,
    env: WipeEnv,
    obs: Obs,
    grid: GridSpec,
    wiped: Iterable[Cell],
    current: Cell,
    target: Cell,
    act: StepAct,
    *,
    max_ticks: int = DEFAULT_STEP_TICKS,
    tolerance: float = WIPE_GOAL_TOLERANCE,
    spec_key: SpecKey | None = None,
    camera: CameraLike = "desk",
    hold_frames: int = DEFAULT_HOLD_FRAMES,
) -> FeedbackStepClip:
    """Film the arm driving the sponge from `current` to the planned `target` cell.

    `env` is positioned already (sponge on the current cell) and `obs` is its latest
    observation. The goal is set to the target cell's centre, then `act` runs tick by
    tick until the tip is within `tolerance` of it or `max_ticks` pass. The grid shows
    `wiped` cells tinted, the current cell outlined white, the target orange with an
    arrow; a cell the sponge enters while pressing is tinted as it goes. With
    `spec_key`, a clip already on disk under that key is reused (the step still runs,
    for its outcome), so retries cost no rendering. The last frame is held for
    `hold_frames` more frames, so the arrival reads before the video stops.
    """
    _check_ticks("max_ticks", max_ticks)
    if isinstance(hold_frames, bool) or not isinstance(hold_frames, int) or hold_frames < 0:
        raise ValueError(f"hold_frames={hold_frames!r} must be an int >= 0")
    if not tolerance > 0:
        raise ValueError(f"tolerance={tolerance!r} m must be > 0")
    decor = GridDecor(grid, frozenset(wiped), current, target)
    obs = _set_goal(env, obs, grid.cell_center(*target))
    nominal = nominal_press_force(env)
    goal = env.goal
    cached = renderer.lookup(spec_key) if spec_key is not None else None
    forces: list[float] = []
    max_force = 0.0
    reached = False
    with renderer.writer(spec_key) as writer:
        last: list[NDArray[np.uint8]] = []

        def film(force: float) -> None:
            if cached is None:
                frame = renderer.frame(
                    env.scene, force=force, nominal_force=nominal, grid=decor, camera=camera
                )
                writer.append(frame)
                last[:] = [frame]

        film(_normal_force(env))
        for _ in range(max_ticks):
            obs, _, _, _, info = env.step(act(env, obs))
            force = float(info["contact_force"])
            forces.append(force)
            max_force = max(max_force, float(info["max_contact_force"]))
            if force >= CONTACT_MIN_FORCE:
                x, y = env.scene.tool_pos[:2]
                decor = decor.with_wiped([grid.cell_of(float(x), float(y))])
            film(force)
            if float(np.linalg.norm(env.scene.tool_pos[:2] - goal)) < tolerance:
                reached = True
                break
        if cached is None:
            for _ in range(hold_frames):
                writer.append(last[0])
        clip = cached if cached is not None else writer.finish()
    x, y = (float(v) for v in env.scene.tool_pos[:2])
    outcome = FeedbackStepOutcome(
        reached=reached,
        ticks=len(forces),
        tool_xy=(x, y),
        cell=grid.cell_of(x, y),
        target=target,
        contact_forces=tuple(forces),
        max_contact_force=max_force,
    )
    return FeedbackStepClip(clip, outcome, obs)


def _normal_force(env: TaskEnv) -> float:
    f = env.scene.tool_contact_force()
    return float(f[2]) if env.task == "wipe" else float(np.linalg.norm(f))


# -- preference clips -------------------------------------------------------------------
@dataclass(frozen=True)
class ClipSummary:
    """What a person can read off one preference clip (and what the sim knows of it)."""

    task: str
    phi: float
    """The candidate φ the controller was conditioned on."""
    ticks: int
    in_band_fraction: float | None = None
    """Wipe: mean over ticks of the fraction of force samples in [1 N, 60 N]."""
    mean_contact_force: float | None = None
    """Wipe: mean normal force over the clip (N)."""
    force_deviation: float | None = None
    """Wipe: mean |F - F_nominal| / F_nominal (see `ClipOutcome`)."""
    final_distance: float | None = None
    """Push: final cube-to-target distance (m)."""
    frame_scores: tuple[float, ...] = ()

    def to_outcome(self) -> ClipOutcome:
        """The simulated teachers' view of this clip (`core.humans`)."""
        if self.task == "wipe":
            assert self.in_band_fraction is not None
            return ClipOutcome(
                "wipe",
                contact_in_band_fraction=min(1.0, self.in_band_fraction),
                force_deviation=self.force_deviation,
                frame_scores=self.frame_scores or None,
            )
        assert self.final_distance is not None
        return ClipOutcome(
            "push", final_distance=self.final_distance, frame_scores=self.frame_scores or None
        )


@dataclass(frozen=True)
class PreferenceClip:
    clip: Clip
    summary: ClipSummary


def _state_of(env: TaskEnv) -> NDArray[np.float64]:
    d = env.scene.data
    return np.concatenate((d.qpos, d.qvel, env.stack.x0))


def render_preference_clips(
    renderer: ClipRenderer,
    reset: ResetFn,
    candidates: Sequence[float],
    act: PhiAct,
    *,
    ticks: int = DEFAULT_CLIP_TICKS,
    spec_key: SpecKey | None = None,
    camera: CameraLike | None = None,
) -> list[PreferenceClip]:
    """One clip per candidate φ, each from the same start state `reset()` returns.

    The controller runs conditioned on the candidate in the true env for `ticks`
    ticks or until the episode ends. Raises ValueError for fewer than two candidates,
    non-finite ones, or a `reset` that does not reproduce the same start state.
    `camera` defaults to "side" for wipe (contact reads side-on) and "push" for push.
    With `spec_key`, clip i is keyed by (spec_key, i, φ_i) and reused from disk.
    """
    phis = [float(p) for p in candidates]
    if len(phis) < MIN_CANDIDATES:
        raise ValueError(
            f"a preference query needs N >= {MIN_CANDIDATES} candidates, got N={len(phis)}: {phis}"
        )
    if not all(math.isfinite(p) for p in phis):
        raise ValueError(f"candidates must be finite, got {phis}")
    _check_ticks("ticks", ticks)
    start_state: NDArray[np.float64] | None = None
    out: list[PreferenceClip] = []
    for i, phi in enumerate(phis):
        env, obs = reset()
        state = _state_of(env)
        if start_state is None:
            start_state = state
        elif state.shape != start_state.shape or not np.array_equal(state, start_state):
            raise ValueError(
                f"reset() gave candidate {i} (phi={phi}) a different start state than "
                "candidate 0: pass a reset that re-seeds with the same seed and options"
            )
        key = None if spec_key is None else {"query": spec_key, "index": i, "phi": phi}
        cam = camera if camera is not None else ("side" if env.task == "wipe" else "push")
        cached = renderer.lookup(key) if key is not None else None
        with renderer.writer(key) as writer:
            summary = _run_candidate(
                renderer, env, obs, phi, act, ticks, cam, None if cached is not None else writer
            )
            clip = cached if cached is not None else writer.finish()
        out.append(PreferenceClip(clip, summary))
    return out


def _run_candidate(
    renderer: ClipRenderer,
    env: TaskEnv,
    obs: Obs,
    phi: float,
    act: PhiAct,
    ticks: int,
    camera: CameraLike,
    writer: ClipWriter | None,
) -> ClipSummary:
    nominal = nominal_press_force(env)

    def film(force: float) -> None:
        if writer is not None:
            writer.append(
                renderer.frame(env.scene, force=force, nominal_force=nominal, camera=camera)
            )

    film(_normal_force(env))
    in_band = force_sum = dev = 0.0
    per_tick: list[float] = []
    info: dict[str, Any] = {}
    n = 0
    for _ in range(ticks):
        obs, _, terminated, truncated, info = env.step(act(env, obs, phi))
        n += 1
        force = float(info["contact_force"])
        film(force)
        if env.task == "wipe":
            in_band += float(info["in_band_fraction"])
            force_sum += force
            if nominal:
                dev += abs(force - nominal) / nominal
            per_tick.append(float(info["in_band_fraction"]))
        else:
            per_tick.append(-float(info["cube_distance"]))
        if terminated or truncated:
            break
    if env.task == "wipe":
        return ClipSummary(
            "wipe",
            phi,
            n,
            in_band_fraction=in_band / n,
            mean_contact_force=force_sum / n,
            force_deviation=dev / n if nominal else None,
            frame_scores=tuple(f / n for f in per_tick),
        )
    return ClipSummary(
        "push",
        phi,
        n,
        final_distance=float(info["cube_distance"]),
        frame_scores=tuple(per_tick),
    )
