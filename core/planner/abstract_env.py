"""The abstract wiping MDP run through the real control stack (paper §3, §5.2).

One `AbstractEnv.step(move)` is one planner step of the hierarchical controller:
π_abstract picks a Move, the goal g is the centre of the neighbouring cell, the
low-level controller (π_actual, or the scripted expert P) drives `WipeEnv` tick by
tick until the sponge arrives within the goal tolerance or the step times out, and
if it missed, the grid state resyncs to the cell that is really under the sponge.
The sponge stays pressed on the desk while it moves: that motion is the wiping.

Wall bumps run no ticks (the sponge stays put), so they cost no simulation time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE, WIPE_GOAL_TOLERANCE, WipeEnv
from core.humans.outcomes import StepOutcome
from core.planner.grid import Cell, GridSpec, GridTransition, GridWorld, Move
from core.policy.controller import ExpertController, LowLevelController
from core.sim.params import DESK_HEIGHT_DEFAULT, WORKSPACE_X, WORKSPACE_Y, check_desk_height
from core.types import FloatArray


@dataclass(frozen=True)
class AbstractEnvConfig:
    """How the grid is laid over the desk and how long π_actual gets per planner step."""

    rows: int = 4
    """Grid rows R (along +x, away from the robot base); 2..12."""
    cols: int = 4
    """Grid columns C (along +y, to the robot's left); 2..12."""
    start: Cell = (0, 0)
    """Cell the sponge starts each episode on (it counts as wiped)."""
    max_steps: int | None = None
    """Planner steps per episode; None gives GridWorld's default of 3·R·C."""
    max_ticks_per_step: int = 60
    """Timeout of one planner step in 20 Hz ticks (3 s; a one-cell slide takes ~15-25)."""
    arrival_tolerance: float = WIPE_GOAL_TOLERANCE
    """The sponge has arrived when its tip is this close (xy, m) to the cell centre."""
    settle_ticks: int = 40
    """Ticks at reset that lower the sponge onto the start cell before the first step:
    the wipe env starts 0.87 m high whatever the desk (no φ in the start) and descends
    at most 0.10 m/s, so a 0.76 m desk is reached and pressed within ~1.5 s."""
    desk_height: float = DESK_HEIGHT_DEFAULT
    """True desk height φ of the simulated scene (m)."""
    believed_phi: float | None = None
    """φ handed to the controller (an SI estimate); None passes the true desk height."""

    def __post_init__(self) -> None:
        check_desk_height(self.desk_height)
        if self.believed_phi is not None:
            check_desk_height(self.believed_phi)
        if self.max_ticks_per_step < 1:
            raise ValueError(f"max_ticks_per_step must be >= 1, got {self.max_ticks_per_step}")
        if self.settle_ticks < 0:
            raise ValueError(f"settle_ticks must be >= 0, got {self.settle_ticks}")
        if not self.arrival_tolerance > 0:
            raise ValueError(f"arrival_tolerance must be > 0 m, got {self.arrival_tolerance}")
        self.grid_spec()  # grid sizes below 2 x 2 or beyond the desk's reach fail here

    def grid_spec(self) -> GridSpec:
        """The R x C grid over the desk; raises ValueError for sizes the arm cannot wipe."""
        spec = GridSpec.for_desk(self.rows, self.cols)
        (x_lo, x_hi), (y_lo, y_hi) = spec.x_range, spec.y_range
        if x_lo < WORKSPACE_X[0] or x_hi > WORKSPACE_X[1]:
            raise ValueError(f"grid x range {spec.x_range} is beyond the reach {WORKSPACE_X}")
        if y_lo < WORKSPACE_Y[0] or y_hi > WORKSPACE_Y[1]:
            raise ValueError(f"grid y range {spec.y_range} is beyond the reach {WORKSPACE_Y}")
        return spec


@dataclass
class ForceStats:
    """Running contact-force statistics over the ticks of an episode or a step."""

    ticks: int = 0
    force_sum: float = 0.0
    max_force: float = 0.0
    in_band_sum: float = 0.0
    contact_sum: float = 0.0

    def add(self, info: dict[str, Any]) -> None:
        """Fold in one WipeEnv tick's `info` (each is a mean over its force samples)."""
        self.ticks += 1
        self.force_sum += float(info["contact_force"])
        self.max_force = max(self.max_force, float(info["max_contact_force"]))
        self.in_band_sum += float(info["in_band_fraction"])
        self.contact_sum += float(info["contact_fraction"])

    @property
    def mean_force(self) -> float:
        return self.force_sum / self.ticks if self.ticks else 0.0

    @property
    def in_band_fraction(self) -> float:
        """Fraction of force samples with CONTACT_MIN_FORCE <= Fz <= SAFE_MAX_FORCE."""
        return self.in_band_sum / self.ticks if self.ticks else 1.0

    @property
    def contact_fraction(self) -> float:
        return self.contact_sum / self.ticks if self.ticks else 1.0


@dataclass(frozen=True)
class AbstractStep:
    """What one planner step did, in the abstract MDP and on the desk."""

    state: int
    """π_abstract's state index before the step (GridWorld.state_index)."""
    move: Move
    goal_cell: Cell
    """The cell `move` aimed at (the current cell for a wall bump)."""
    transition: GridTransition
    next_state: int
    step_index: int
    """0-based index of this step in its episode (what delayed feedback refers to)."""
    ticks: int
    """WipeEnv ticks the low-level controller ran (0 for a wall bump)."""
    arrived: bool
    """The sponge reached the goal within the tolerance before the timeout."""
    tool_xy: tuple[float, float]
    mean_contact_force: float
    max_contact_force: float
    in_band_fraction: float

    @property
    def outcome(self) -> StepOutcome:
        """What a person watching this step sees: the simulated teacher's input."""
        tr = self.transition
        return StepOutcome(tr.entered_unwiped, tr.revisit, tr.wall_bump, self.step_index)

    @property
    def done(self) -> bool:
        return self.transition.done

    def to_row(self) -> dict[str, Any]:
        """A JSON-ready record of the step, as a server stores it before feedback arrives."""
        tr = self.transition
        return {
            "step_index": self.step_index,
            "state": self.state,
            "action": int(self.move),
            "next_state": self.next_state,
            "cell": list(tr.cell),
            "goal_cell": list(self.goal_cell),
            "entered_unwiped": tr.entered_unwiped,
            "revisit": tr.revisit,
            "wall_bump": tr.wall_bump,
            "resynced": tr.resynced,
            "done": tr.done,
            "ticks": self.ticks,
            "arrived": self.arrived,
            "mean_contact_force": self.mean_contact_force,
            "max_contact_force": self.max_contact_force,
            "in_band_fraction": self.in_band_fraction,
        }


@dataclass(frozen=True)
class AbstractEpisodeMetrics:
    """Per-episode performance of the hierarchical controller."""

    coverage: float
    """Fraction of grid cells wiped (the paper's Fig 4a measure)."""
    revisits: int
    wall_bumps: int
    steps: int
    misses: int
    """Planner steps where π_actual missed its goal and the grid resynced."""
    ticks: int
    """Low-level ticks run by the planner steps (settling at reset excluded)."""
    mean_contact_force: float
    max_contact_force: float
    in_band_fraction: float
    contact_coverage: float
    """Fraction of cells the sponge tip was over while pressing (>= 1 N), from the ticks."""

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


@dataclass
class FeedbackTally:
    """How much feedback an episode took: what a person would have had to give."""

    total: int = 0
    """Steps (or events) judged, silent f = 0 included."""
    positive: int = 0
    negative: int = 0
    max_wall_run: int = 0
    """The longest run of consecutive wall bumps in the episode (the planner's, if tallied)."""

    @property
    def nonzero(self) -> int:
        return self.positive + self.negative

    def add(self, f: int) -> None:
        self.total += 1
        self.positive += f > 0
        self.negative += f < 0


@dataclass
class _Episode:
    forces: ForceStats = field(default_factory=ForceStats)
    misses: int = 0
    touched: int = 0  # bitmask of cells under the sponge while in contact


def _load_pi_actual() -> LowLevelController:
    """π_actual from its checkpoint (FileNotFoundError without one; torch loads lazily)."""
    from core.policy.learned import load_controller

    return load_controller("wipe")


def controller_by_name(name: str) -> tuple[LowLevelController, str]:
    """The low-level controller to run, and a label saying which one it is.

    "expert": the scripted expert P; "pi_actual": the trained π_actual (raises if no
    checkpoint); "auto": π_actual if a checkpoint loads, otherwise the expert.
    """
    if name == "expert":
        return ExpertController(), "expert"
    if name not in ("auto", "pi_actual"):
        raise ValueError(f"controller must be 'auto', 'pi_actual' or 'expert', got {name!r}")
    try:
        return _load_pi_actual(), "pi_actual"
    except (ImportError, FileNotFoundError) as err:
        if name == "pi_actual":
            raise
        return ExpertController(), f"expert (pi_actual unavailable: {err})"


TickHook = Callable[[WipeEnv, Mapping[str, Any], bool], None]
"""`on_tick(env, info, last)`: called after each tick of a planner step."""


class AbstractEnv:
    """M_abstract on top of M_actual: planner steps executed by a low-level controller.

    Keeps one WipeEnv alive across episodes (it is reset, not rebuilt). The
    controller is any `LowLevelController`: π_actual or the expert P.
    """

    def __init__(
        self,
        controller: LowLevelController | None = None,
        config: AbstractEnvConfig | None = None,
        env: WipeEnv | None = None,
    ) -> None:
        self.config = config or AbstractEnvConfig()
        self.spec = self.config.grid_spec()
        self.world = GridWorld(self.spec, self.config.start, self.config.max_steps)
        self.controller: LowLevelController = controller or ExpertController()
        self.env = env or WipeEnv(max_steps=10**9)
        self.obs: FloatArray = np.zeros(self.env.observation_space.shape or (27,))
        self._ep = _Episode()
        self._steps_taken: list[AbstractStep] = []

    @property
    def n_states(self) -> int:
        return self.world.n_states

    @property
    def phi(self) -> float:
        cfg = self.config
        return cfg.desk_height if cfg.believed_phi is None else cfg.believed_phi

    @property
    def tool_xy(self) -> tuple[float, float]:
        x, y = self.env.scene.tool_pos[:2]
        return float(x), float(y)

    @property
    def state(self) -> int:
        return self.world.state_index()

    @property
    def done(self) -> bool:
        return self.world.done

    def reset(self, seed: int | None = None) -> int:
        """New episode: sponge pressed onto the start cell's centre; returns the state."""
        start_xy = self.spec.cell_center(*self.config.start)
        self.obs, _ = self.env.reset(
            seed=seed,
            options={"desk_height": self.config.desk_height, "start": start_xy, "goal": start_xy},
        )
        for _ in range(self.config.settle_ticks):
            self.obs, *_ = self.env.step(self.controller.action(self.env, self.obs, self.phi))
        self._ep = _Episode()
        self._steps_taken = []
        return self.world.reset()

    def _set_goal(self, xy: tuple[float, float]) -> None:
        goal = np.array(xy, dtype=float)
        self.env.goal = goal
        self.env.scene.set_goal_marker(goal)
        self.obs = self.obs.copy()
        self.obs[WipeEnv.OBS["goal"]] = goal  # the controller sees the new g at once

    def step(self, move: Move | int, on_tick: TickHook | None = None) -> AbstractStep:
        """Execute one planner step through the control stack.

        `on_tick(env, info, last)` runs after every 20 Hz tick of the drive (a camera
        films through it); a wall bump runs no ticks."""
        if self.world.done:
            raise RuntimeError("episode is over: call reset()")
        move = Move(move)
        state = self.world.state_index()
        goal_cell = self.world.target(move)
        forces = ForceStats()
        arrived = True
        if goal_cell == self.world.cell:
            transition = self.world.step(move)  # a wall bump: the arm does not move
        else:
            arrived = self._drive_to(self.spec.cell_center(*goal_cell), forces, on_tick)
            actual = self.spec.cell_of(*self.tool_xy)
            if arrived and actual == goal_cell:
                transition = self.world.step(move)
            else:
                self._ep.misses += 1
                transition = self.world.resync(actual)
        step = AbstractStep(
            state=state,
            move=move,
            goal_cell=goal_cell,
            transition=transition,
            next_state=self.world.state_index(),
            step_index=len(self._steps_taken),
            ticks=forces.ticks,
            arrived=arrived,
            tool_xy=self.tool_xy,
            mean_contact_force=forces.mean_force,
            max_contact_force=forces.max_force,
            in_band_fraction=forces.in_band_fraction,
        )
        self._steps_taken.append(step)
        return step

    def _drive_to(
        self, goal_xy: tuple[float, float], forces: ForceStats, on_tick: TickHook | None
    ) -> bool:
        """Run the controller tick by tick until arrival or timeout; True if it arrived."""
        self._set_goal(goal_xy)
        ticks = self.config.max_ticks_per_step
        for tick in range(1, ticks + 1):
            action = self.controller.action(self.env, self.obs, self.phi)
            self.obs, _, _, _, info = self.env.step(action)
            forces.add(info)
            self._ep.forces.add(info)
            if info["contact_force"] >= CONTACT_MIN_FORCE:
                self._ep.touched |= 1 << self.spec.index(*self.spec.cell_of(*self.tool_xy))
            arrived = bool(info["goal_distance"] < self.config.arrival_tolerance)
            if on_tick is not None:
                on_tick(self.env, info, arrived or tick == ticks)
            if arrived:
                return True
        return False

    def metrics(self) -> AbstractEpisodeMetrics:
        """Metrics of the episode so far."""
        grid = self.world.metrics()
        touched = self._ep.touched | 1 << self.spec.index(*self.config.start)
        f = self._ep.forces
        return AbstractEpisodeMetrics(
            coverage=grid.coverage,
            revisits=grid.revisits,
            wall_bumps=grid.wall_bumps,
            steps=grid.steps,
            misses=self._ep.misses,
            ticks=f.ticks,
            mean_contact_force=f.mean_force,
            max_contact_force=f.max_force,
            in_band_fraction=f.in_band_fraction,
            contact_coverage=touched.bit_count() / self.spec.n_cells,
        )

    def close(self) -> None:
        self.env.close()


__all__ = [
    "CONTACT_MIN_FORCE",
    "SAFE_MAX_FORCE",
    "AbstractEnv",
    "AbstractEnvConfig",
    "AbstractEpisodeMetrics",
    "AbstractStep",
    "FeedbackTally",
    "ForceStats",
    "controller_by_name",
]
