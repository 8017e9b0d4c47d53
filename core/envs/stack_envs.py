"""Gymnasium environments for the two tasks, driven through the full control stack.

Actions are normalised Cartesian velocities of the trajectory point x_0 (3 values in
[-1, 1], scaled by `ExpertConfig.max_speed`); one `step` is one 20 Hz policy tick of
25 physics steps through admittance, IK and SPD. The unknown parameter φ (desk height
or cube mass) is never in the observation; it travels in `info` for data collection.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from core.control.admittance import AdmittanceGains
from core.control.expert import ExpertConfig, push_expert_velocity, wipe_expert_velocity
from core.control.stack import ControlStack, StackConfig
from core.sim.params import (
    CUBE_MASS_DEFAULT,
    DESK_HEIGHT_DEFAULT,
    WORKSPACE_X,
    WORKSPACE_Y,
    check_cube_mass,
    check_desk_height,
    check_goal,
)
from core.sim.scene import Scene
from core.types import FloatArray, Task

CONTACT_MIN_FORCE = 1.0
"""Contact counts as wiping from this normal force on (N), as in robosuite's Wipe."""
SAFE_MAX_FORCE = 60.0
"""Above this normal force the contact is unsafe (N)."""
WIPE_GOAL_TOLERANCE = 0.015
MIN_START_GOAL_DISTANCE = 3 * WIPE_GOAL_TOLERANCE
"""Random Wipe goals are at least this far (m, xy) from the random start."""
"""Wipe goals count as reached within this xy distance of the tool tip (m)."""
PUSH_SUCCESS_DISTANCE = 0.02
"""Push succeeds with the cube centre within this xy distance of the target (m)."""
PUSH_MIN_SEPARATION = 0.10
"""Random push targets lie at least this far from the cube's start (m)."""
PUSH_NOSLIP_ITERATIONS = 20
"""MuJoCo noslip solver iterations in the push scene (see `PushEnv`)."""
PUSH_DAMPING_RATIO = 2.0
"""xy admittance damping of the push stack relative to critical for M = 2 kg: the soft
K lets the pusher ring against a heavy cube's stick-slip, overdamping calms it."""
"""MuJoCo noslip solver iterations in the push scene (see `PushEnv`)."""


WIPE_FORCE_LIMIT = 30.0
"""Saturation of the wipe admittance's z spring (N): however deep x_0 is commanded the
steady press stays at min(K_d·depth, 30 N)."""
WIPE_APPROACH_SPEED = 0.10
"""Bound on x_0's z speed in the wipe stack (m/s, two thirds of the policy's top
speed). The damping adds D_d·v = 12 N on top of the spring's 30 N once pressing, and
first contact at this speed stays below 45 N; at 0.15 m/s the impact alone reached
55-59 N (Fig 6 trajectories, desired height 0.60 m)."""


WIPE_APPROACH_HEIGHT = 0.87
"""Every wipe episode starts with the tool tip at rest at this height (m), 1 cm above the
highest desk of Φ (0.86 m), whatever the true desk height: the start state carries no
φ, and SI learns the desk height only from the descent and the contact."""
WIPE_X0_Z_RANGE = (0.62, 1.11)
"""Bounds of x_0's z in wipe (m), fixed so that the clamp does not depend on φ either."""


def wipe_stack_config() -> StackConfig:
    """Compliant on z only: the sponge presses with about K_d · depth, force-limited."""
    return StackConfig(
        admittance=AdmittanceGains(
            mass=np.array([2.0, 2.0, 2.0]),
            damping=np.array([120.0, 120.0, 120.0]),
            stiffness=np.array([np.inf, np.inf, 500.0]),
            force_limit=WIPE_FORCE_LIMIT,
        ),
        max_compliant_speed=WIPE_APPROACH_SPEED,
    )


def push_stack_config(expert: ExpertConfig) -> StackConfig:
    """Compliant in xy: the pusher lags the cube's friction by μ·m·g / K_d.

    Damping D = 2ζ·sqrt(K·M) for the 2 kg desired inertia, ζ = PUSH_DAMPING_RATIO.
    """
    k = expert.push_stiffness
    d = 2.0 * PUSH_DAMPING_RATIO * float(np.sqrt(k * 2.0))
    return StackConfig(
        admittance=AdmittanceGains(
            mass=np.array([2.0, 2.0, 2.0]),
            damping=np.array([d, d, 120.0]),
            stiffness=np.array([k, k, np.inf]),
        )
    )


def _quat_from_xmat(R: FloatArray) -> FloatArray:
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R.reshape(-1))
    return quat


class _StackEnv(gym.Env[FloatArray, NDArray[np.float32]]):
    """Shared plumbing: scene, stack, action scaling, and the arm part of observations."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012
    task: ClassVar[Task]
    ARM_OBS: ClassVar[dict[str, slice]] = {
        "q": slice(0, 6),
        "qd": slice(6, 12),
        "tool_pos": slice(12, 15),
        "tool_quat": slice(15, 19),
        "force": slice(19, 22),
        "x0": slice(22, 25),
    }

    def __init__(
        self,
        render_mode: str | None = None,
        expert: ExpertConfig | None = None,
        stack: StackConfig | None = None,
        max_steps: int = 120,
        width: int = 320,
        height: int = 240,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not one of ['rgb_array']")
        self.render_mode = render_mode
        self.expert = expert or ExpertConfig()
        self.scene = Scene(self.task)
        self.stack = ControlStack(self.scene, stack or self._default_stack())
        self.max_steps = max_steps
        self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._width, self._height = width, height
        self._renderer: Any = None
        self._steps = 0

    def _default_stack(self) -> StackConfig:
        raise NotImplementedError

    def _arm_obs(self) -> FloatArray:
        s = self.scene
        return np.concatenate(
            (
                s.q,
                s.qd,
                s.tool_pos,
                _quat_from_xmat(s.tool_xmat),
                s.external_force(),
                self.stack.x0,
            )
        )

    def _clip_x0(self, x0: FloatArray, z_lo: float, z_hi: float) -> FloatArray:
        margin = 0.05  # x_0 may stray a little past the goal region, not off the desk
        # Scalar min/max: np.clip on three scalars costs more than the rest of a tick's
        # bookkeeping; the result is the same (bounds are lo <= hi).
        x, y, z = float(x0[0]), float(x0[1]), float(x0[2])
        return np.array(
            [
                min(max(x, WORKSPACE_X[0] - margin), WORKSPACE_X[1] + margin),
                min(max(y, WORKSPACE_Y[0] - margin), WORKSPACE_Y[1] + margin),
                min(max(z, z_lo), z_hi),
            ]
        )

    def _advance(self, action: NDArray[np.floating[Any]], z_lo: float, z_hi: float) -> FloatArray:
        a = np.clip(np.asarray(action, dtype=float).reshape(3), -1.0, 1.0)
        velocity = a * self.expert.max_speed
        x0_next = self._clip_x0(self.stack.x0 + velocity * self.stack.config.policy_dt, z_lo, z_hi)
        log = self.stack.tick(x0_next, log=True)
        assert log is not None
        self._steps += 1
        return log.contact_fz

    @property
    def steps(self) -> int:
        """Policy ticks since the last reset (the episode ends at `max_steps`)."""
        return self._steps

    @steps.setter
    def steps(self, value: int) -> None:
        """Set when a saved simulation state is restored mid-episode."""
        if value < 0:
            raise ValueError(f"steps must be >= 0, got {value}")
        self._steps = int(value)

    def velocity_to_action(self, velocity: FloatArray) -> NDArray[np.float32]:
        """Express an x_0 velocity (m/s) as this env's normalised action."""
        return np.clip(velocity / self.expert.max_speed, -1.0, 1.0).astype(np.float32)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.scene.model, self._height, self._width)
        self._renderer.update_scene(self.scene.data, camera="desk_cam")
        frame: NDArray[np.uint8] = self._renderer.render()
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class WipeEnv(_StackEnv):
    """Slide the sponge to a goal on the desk while keeping contact in the safe band.

    Observation: q, q̇, tool-tip position and orientation, bias-corrected tool force,
    the trajectory point x_0, and the goal xy (27 values). φ = desk height.
    Options for `reset`: `desk_height`, `goal` (xy), `start` (xy).
    """

    task = "wipe"
    OBS: ClassVar[dict[str, slice]] = {**_StackEnv.ARM_OBS, "goal": slice(25, 27)}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(27,), dtype=np.float64)
        self.goal = np.array([0.5, 0.0])

    def _default_stack(self) -> StackConfig:
        return wipe_stack_config()

    def _random_xy(self) -> FloatArray:
        return np.array(
            [self.np_random.uniform(*WORKSPACE_X), self.np_random.uniform(*WORKSPACE_Y)]
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = options or {}
        height = check_desk_height(opts.get("desk_height", DESK_HEIGHT_DEFAULT))
        self.scene.reset_home()
        self.scene.set_desk_height(height)
        start = np.array(check_goal(opts["start"])) if "start" in opts else self._random_xy()
        if "goal" in opts:
            self.goal = np.array(check_goal(opts["goal"]))
        else:
            # A goal drawn on top of the start would end the episode in its first ticks
            # (no slices for system ID, nothing to watch): draw again. Rare (~2 % of
            # draws), so other seeds' episodes are unchanged.
            self.goal = self._random_xy()
            while np.linalg.norm(self.goal - start) < MIN_START_GOAL_DISTANCE:
                self.goal = self._random_xy()
        self.scene.set_goal_marker(self.goal)
        # Start from a fixed approach height above every desk of Φ (no φ in the start).
        self.stack.settle_to(np.array([start[0], start[1], WIPE_APPROACH_HEIGHT]))
        self._steps = 0
        return self._obs(), self._info(np.zeros(1))

    def _obs(self) -> FloatArray:
        return np.concatenate((self._arm_obs(), self.goal))

    def goal_distance(self) -> float:
        return float(np.linalg.norm(self.scene.tool_pos[:2] - self.goal))

    def _info(self, contact_fz: FloatArray) -> dict[str, Any]:
        in_contact = contact_fz >= CONTACT_MIN_FORCE
        in_band = in_contact & (contact_fz <= SAFE_MAX_FORCE)
        n = contact_fz.shape[0]
        distance = self.goal_distance()
        return {
            "contact_force": float(contact_fz.mean()),
            "max_contact_force": float(contact_fz.max()),
            "contact_fraction": int(np.count_nonzero(in_contact)) / n,
            "in_band_fraction": int(np.count_nonzero(in_band)) / n,
            "goal_distance": distance,
            "is_success": distance < WIPE_GOAL_TOLERANCE,
            "desk_height": self.scene.desk_height,
            "phi": self.scene.desk_height,
        }

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        contact_fz = self._advance(action, *WIPE_X0_Z_RANGE)
        info = self._info(contact_fz)
        reward = -info["goal_distance"] + 0.1 * info["in_band_fraction"]
        terminated = bool(info["is_success"])
        truncated = self._steps >= self.max_steps
        return self._obs(), float(reward), terminated, truncated, info

    def expert_action(self, desk_height: float | None = None) -> NDArray[np.float32]:
        """What P commands now, believing the desk is at `desk_height` (default: true φ)."""
        h = self.scene.desk_height if desk_height is None else desk_height
        v = wipe_expert_velocity(self.stack.x0, self.goal, h, self.expert)
        return self.velocity_to_action(v)


class PushEnv(_StackEnv):
    """Push a 50 mm cube of unknown mass to a target on the desk.

    Observation: the arm part as in Wipe, then the cube centre and the target xy
    (30 values). φ = cube mass. Options: `cube_mass`, `cube_start` (xy), `target` (xy).
    """

    task = "push"
    OBS: ClassVar[dict[str, slice]] = {
        **_StackEnv.ARM_OBS,
        "cube_pos": slice(25, 28),
        "cube_xy": slice(25, 27),
        "target": slice(28, 30),
    }
    """`cube_xy` is the cube's position on the desk: system ID keeps it, not the
    cube's height, which sinks into MuJoCo's soft contact by an amount that grows with
    the mass (a simulation artefact that would hand SI the mass at rest)."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("max_steps", 200)
        super().__init__(**kwargs)
        # MuJoCo's soft contacts let the cube creep under a steady push below μ·m·g
        # (~2 mm/s), undoing the mass-dependent stopping point; noslip iterations make
        # static friction hold (creep < 0.2 mm/s).
        self.scene.model.opt.noslip_iterations = PUSH_NOSLIP_ITERATIONS
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(30,), dtype=np.float64)
        self.target = np.array([0.5, 0.1])

    def _default_stack(self) -> StackConfig:
        return push_stack_config(self.expert)

    def _random_layout(self) -> tuple[FloatArray, FloatArray]:
        rng = self.np_random
        # Keep the cube off the workspace edge so the pusher can get behind it.
        inner_x = (WORKSPACE_X[0] + 0.08, WORKSPACE_X[1] - 0.05)
        inner_y = (WORKSPACE_Y[0] + 0.06, WORKSPACE_Y[1] - 0.06)
        while True:
            start = np.array([rng.uniform(*inner_x), rng.uniform(*inner_y)])
            target = np.array([rng.uniform(*inner_x), rng.uniform(*inner_y)])
            if np.linalg.norm(target - start) >= PUSH_MIN_SEPARATION:
                return start, target

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[FloatArray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = options or {}
        mass = check_cube_mass(opts.get("cube_mass", CUBE_MASS_DEFAULT))
        self.scene.reset_home()
        self.scene.set_desk_height(DESK_HEIGHT_DEFAULT)
        self.scene.set_cube_mass(mass)
        start, target = self._random_layout()
        if "cube_start" in opts:
            start = np.array(check_goal(opts["cube_start"]))
        if "target" in opts:
            target = np.array(check_goal(opts["target"]))
        self.target = target
        self.scene.set_cube_xy(start)
        self.scene.set_target_marker(target)
        # Park the pusher high above the desk near the arm's side of the cube.
        park = np.array([WORKSPACE_X[0], start[1], DESK_HEIGHT_DEFAULT + self.expert.clearance])
        self.stack.settle_to(park)
        self._steps = 0
        return self._obs(), self._info(np.zeros(1))

    def _obs(self) -> FloatArray:
        return np.concatenate((self._arm_obs(), self.scene.cube_pos, self.target))

    def cube_distance(self) -> float:
        return float(np.linalg.norm(self.scene.cube_pos[:2] - self.target))

    def _info(self, contact_fz: FloatArray) -> dict[str, Any]:
        dist = self.cube_distance()
        return {
            "contact_force": float(np.linalg.norm(self.scene.tool_contact_force())),
            "cube_distance": dist,
            "is_success": dist < PUSH_SUCCESS_DISTANCE,
            "cube_mass": self.scene.cube_mass,
            "phi": self.scene.cube_mass,
        }

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[FloatArray, float, bool, bool, dict[str, Any]]:
        h = self.scene.desk_height
        contact_fz = self._advance(action, h + 0.012, h + 0.25)
        info = self._info(contact_fz)
        reward = -info["cube_distance"]
        truncated = self._steps >= self.max_steps
        # Success ends an episode only once the cube has come to rest near the target.
        settled = float(np.linalg.norm(self.scene.data.qvel[self.scene.cube_dof_adr :][:3])) < 0.01
        terminated = bool(info["is_success"] and settled)
        return self._obs(), float(reward), terminated, truncated, info

    def expert_action(self, cube_mass: float | None = None) -> NDArray[np.float32]:
        """What P commands now, believing the cube weighs `cube_mass` (default: true φ)."""
        m = self.scene.cube_mass if cube_mass is None else cube_mass
        s = self.scene
        v = push_expert_velocity(
            self.stack.x0, s.tool_pos, s.cube_pos, self.target, s.desk_height, m, self.expert
        )
        return self.velocity_to_action(v)


TaskEnv = WipeEnv | PushEnv
"""Either task's environment."""
