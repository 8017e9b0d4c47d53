"""Pretrained COACH: the flat baseline of Fig 4a (paper §5.2).

No abstract layer. A low-level policy chooses the sponge's xy velocity every 20 Hz
tick: a small torch MLP, softmax over eight compass directions at full speed
(0.15 m/s). Its input is what π_abstract's state holds, in low-level form: the
tool-tip xy (normalised over the grid region) and the 4-bit wiped-or-wall mask of
the cell under the sponge. The pressing height is servoed exactly as the expert P
and π_actual do it (z is not learned), so both methods face the same contact task
and differ only in where feedback is applied.

1. Behaviour cloning on a few demonstrations: the expert sliding along a serpentine
   through every cell, its velocity discretised to the same eight directions.
2. COACH directly on the low-level actions. The teacher is the planner's teacher,
   judging cell-coverage events: entering a cell that was not wiped (+1), entering
   one already wiped (-1) or pushing against the grid's edge (-1). Each event ends a
   chunk of ticks, and f is credited to the chunk: θ ← θ + α·f·mean_t ∇log π(a_t|s_t).
   An episode ends when every cell is wiped, after as many events as the planner
   has steps (the same feedback budget), or at a tick limit.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from core.envs import CONTACT_MIN_FORCE, WipeEnv
from core.humans.base import FeedbackTeacher
from core.humans.feedback import DelayedFeedback
from core.humans.outcomes import StepOutcome
from core.humans.registry import make_feedback_teacher
from core.planner.abstract_env import AbstractEnvConfig, FeedbackTally, ForceStats
from core.planner.grid import Cell, GridSpec, Move
from core.types import FloatArray

N_DIRECTIONS = 8
DIRECTIONS: FloatArray = np.array(
    [
        [math.cos(k * 2 * math.pi / N_DIRECTIONS), math.sin(k * 2 * math.pi / N_DIRECTIONS)]
        for k in range(N_DIRECTIONS)
    ]
)
"""Unit xy velocity directions of the flat policy's actions (0 = +x, 2 = +y, ...)."""
N_FEATURES = 2 + len(Move)


@dataclass(frozen=True)
class FlatConfig:
    """Hyper-parameters of the pretrained-COACH baseline."""

    hidden: int = 64
    """Width of the policy MLP's two tanh hidden layers."""
    n_demos: int = 2
    """Demonstrations for behaviour cloning ("a few, limited")."""
    demo_fraction: float = 0.5
    """Share of the serpentine each demo covers before it stops: the demos are limited."""
    demo_jitter: float = 0.02
    """Demos start up to this far (m, per axis) from the start cell's centre."""
    bc_epochs: int = 300
    """Full-batch Adam epochs of behaviour cloning (cross-entropy on the directions)."""
    bc_lr: float = 1e-2
    """Adam learning rate of behaviour cloning."""
    alpha: float = 0.1
    """COACH step size α on the MLP's parameters (plain gradient ascent, Eq 1)."""
    episodes: int = 30
    """COACH training episodes."""
    eval_episodes: int = 3
    """Episodes of the pretrained policy without feedback: its starting coverage."""
    teacher: str = "perfect"
    """Feedback teacher spec for `core.humans.make_feedback_teacher`."""


@dataclass(frozen=True)
class FlatEpisodeMetrics:
    """Per-episode performance of the flat policy, on the planner's cell coverage."""

    coverage: float
    """Fraction of grid cells the sponge tip was over while pressing (>= 1 N)."""
    revisits: int
    wall_bumps: int
    events: int
    """Cell-coverage events the teacher judged (entering a cell, or pushing at an edge)."""
    ticks: int
    mean_contact_force: float
    max_contact_force: float
    in_band_fraction: float

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def neighbour_mask(spec: GridSpec, cell: Cell, wiped: int) -> int:
    """Bit m set when the neighbour of `cell` in direction Move(m) is wiped or a wall."""
    mask = 0
    for move in Move:
        dr, dc = move.delta
        r, c = cell[0] + dr, cell[1] + dc
        if not spec.contains(r, c) or wiped >> spec.index(r, c) & 1:
            mask |= 1 << move
    return mask


def flat_features(spec: GridSpec, tool_xy: tuple[float, float], wiped: int) -> FloatArray:
    """Policy input: tool xy scaled to [-1, 1] over the grid, and the neighbour mask bits."""
    (x_lo, x_hi), (y_lo, y_hi) = spec.x_range, spec.y_range
    x = 2 * (tool_xy[0] - x_lo) / (x_hi - x_lo) - 1
    y = 2 * (tool_xy[1] - y_lo) / (y_hi - y_lo) - 1
    mask = neighbour_mask(spec, spec.cell_of(*tool_xy), wiped)
    return np.array([x, y, *((mask >> m) & 1 for m in Move)], dtype=np.float64)


class FlatPolicy(nn.Module):
    """π_flat(direction | features): an MLP with a softmax over DIRECTIONS."""

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(N_FEATURES, hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
            nn.Linear(hidden, N_DIRECTIONS),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits over the directions."""
        logits: torch.Tensor = self.net(x)
        return logits

    def probs(self, features: FloatArray) -> FloatArray:
        with torch.no_grad():
            logits = self(torch.as_tensor(features, dtype=torch.float32))
            return torch.softmax(logits, -1).double().numpy()

    def sample(self, features: FloatArray, rng: np.random.Generator) -> int:
        p = self.probs(features)
        return int(rng.choice(N_DIRECTIONS, p=p / p.sum()))

    def mean_grad_log_prob(self, features: FloatArray, actions: NDArray[np.int64]) -> torch.Tensor:
        """∇_θ mean_t log π(a_t|s_t) over a chunk, as one flat parameter vector."""
        x = torch.as_tensor(features, dtype=torch.float32)
        a = torch.as_tensor(actions, dtype=torch.int64)
        logp = torch.log_softmax(self(x), -1).gather(1, a[:, None]).mean()
        grads = torch.autograd.grad(logp, list(self.parameters()))
        return torch.cat([g.reshape(-1) for g in grads]).detach()

    def add_to_parameters(self, delta: torch.Tensor) -> None:
        """θ ← θ + delta (delta a flat vector shaped like `mean_grad_log_prob`)."""
        with torch.no_grad():
            offset = 0
            for p in self.parameters():
                n = p.numel()
                p.add_(delta[offset : offset + n].view_as(p))
                offset += n


def make_flat_policy(hidden: int, seed: int) -> FlatPolicy:
    """A freshly initialised policy; the seed fixes its weights without touching torch's RNG."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        return FlatPolicy(hidden)


class FlatWipeTask:
    """WipeEnv driven by per-tick direction choices, with the grid's coverage events.

    A tick's action is DIRECTIONS[k] at full speed in xy plus the expert's height
    servo in z. A component that would take x_0 off the grid region is dropped and
    counts as pushing against the edge (a wall-bump event on its first tick).
    """

    def __init__(
        self,
        config: AbstractEnvConfig | None = None,
        env: WipeEnv | None = None,
        ticks_per_event: int = 20,
    ) -> None:
        self.config = config or AbstractEnvConfig()
        self.spec = self.config.grid_spec()
        n = self.spec.n_cells
        # The same feedback budget as the planner: one judged event per planner step.
        self.max_events = 3 * n if self.config.max_steps is None else self.config.max_steps
        # A chunk with no cell change ends after a planner step's worth of ticks
        # (a one-cell slide takes ~15-20), so motion is budgeted as for the planner.
        self.ticks_per_event = ticks_per_event
        self.max_ticks = ticks_per_event * self.max_events
        self.env = env or WipeEnv(max_steps=10**9)
        self.obs: FloatArray = np.zeros(27)
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.wiped = 1 << self.spec.index(*self.config.start)
        self.cell: Cell = self.config.start
        self.events = self.ticks = self.revisits = self.wall_bumps = 0
        self.forces = ForceStats()
        self._at_wall = False
        self._chunk_ticks = 0

    @property
    def phi(self) -> float:
        cfg = self.config
        return cfg.desk_height if cfg.believed_phi is None else cfg.believed_phi

    @property
    def tool_xy(self) -> tuple[float, float]:
        x, y = self.env.scene.tool_pos[:2]
        return float(x), float(y)

    @property
    def coverage(self) -> float:
        return self.wiped.bit_count() / self.spec.n_cells

    @property
    def done(self) -> bool:
        return (
            self.wiped.bit_count() == self.spec.n_cells
            or self.events >= self.max_events
            or self.ticks >= self.max_ticks
        )

    def features(self) -> FloatArray:
        return flat_features(self.spec, self.tool_xy, self.wiped)

    def reset(self, seed: int | None = None, start_xy: tuple[float, float] | None = None) -> None:
        """Press the sponge onto the start cell (or `start_xy` inside it)."""
        xy = start_xy or self.spec.cell_center(*self.config.start)
        self.obs, _ = self.env.reset(
            seed=seed, options={"desk_height": self.config.desk_height, "start": xy, "goal": xy}
        )
        for _ in range(self.config.settle_ticks):
            self.obs, *_ = self.env.step(self.env.expert_action(self.phi))
        self._reset_counters()
        self.cell = self.spec.cell_of(*self.tool_xy)
        self.wiped = 1 << self.spec.index(*self.cell)

    def step(self, direction: int) -> StepOutcome | None:
        """One tick in `direction`; returns the coverage event that ends a chunk, if any."""
        spec, env = self.spec, self.env
        v = DIRECTIONS[direction].copy()
        x0 = env.stack.x0[:2] + v * env.expert.max_speed * env.stack.config.policy_dt
        ranges = (spec.x_range, spec.y_range)
        blocked = [not lo <= x0[i] <= hi for i, (lo, hi) in enumerate(ranges)]
        v[blocked] = 0.0
        action = env.expert_action(self.phi)
        action[:2] = v
        self.obs, _, _, _, info = env.step(action)
        self.ticks += 1
        self._chunk_ticks += 1
        self.forces.add(info)
        bump = any(blocked) and not self._at_wall
        self._at_wall = any(blocked)
        cell = spec.cell_of(*self.tool_xy)
        pressing = info["contact_force"] >= CONTACT_MIN_FORCE
        if pressing and cell != self.cell:
            fresh = not self.wiped >> spec.index(*cell) & 1
            self.wiped |= 1 << spec.index(*cell)
            self.cell = cell
            return self._event(fresh, not fresh, False)
        if bump:
            return self._event(False, False, True)
        if self._chunk_ticks >= self.ticks_per_event:
            # A planner step's worth of motion that ended on a wiped cell: the
            # planner's step would have been a revisit (or a resynced miss) too.
            return self._event(False, True, False)
        return None

    def _event(self, fresh: bool, revisit: bool, wall_bump: bool) -> StepOutcome:
        event = StepOutcome(fresh, revisit, wall_bump, self.events)
        self.events += 1
        self.revisits += revisit
        self.wall_bumps += wall_bump
        self._chunk_ticks = 0
        return event

    def metrics(self) -> FlatEpisodeMetrics:
        f = self.forces
        return FlatEpisodeMetrics(
            coverage=self.coverage,
            revisits=self.revisits,
            wall_bumps=self.wall_bumps,
            events=self.events,
            ticks=self.ticks,
            mean_contact_force=f.mean_force,
            max_contact_force=f.max_force,
            in_band_fraction=f.in_band_fraction,
        )


def serpentine(spec: GridSpec, start: Cell = (0, 0)) -> list[Cell]:
    """Boustrophedon through every cell from the corner `start`, row by row."""
    rows = range(spec.rows) if start[0] == 0 else range(spec.rows - 1, -1, -1)
    out: list[Cell] = []
    forward = start[1] == 0
    for r in rows:
        cols = range(spec.cols) if forward else range(spec.cols - 1, -1, -1)
        out.extend((r, c) for c in cols)
        forward = not forward
    return out


def expert_direction(tool_xy: tuple[float, float], waypoint: tuple[float, float]) -> int:
    """The direction closest to the straight line from the tool to the waypoint."""
    d = np.subtract(waypoint, tool_xy)
    return int(np.argmax(DIRECTIONS @ d))


def collect_demos(
    task: FlatWipeTask,
    n_demos: int,
    jitter: float,
    rng: np.random.Generator,
    fraction: float = 1.0,
) -> tuple[FloatArray, NDArray[np.int64], list[float]]:
    """Expert serpentines in the flat action space: (features, directions, demo coverages).

    Each demo follows the first `fraction` of the serpentine's cells and stops.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    spec = task.spec
    route = serpentine(spec, task.config.start)
    route = route[: max(2, round(fraction * len(route)))]
    xs: list[FloatArray] = []
    ys: list[int] = []
    coverages: list[float] = []
    centre = spec.cell_center(*task.config.start)
    for _ in range(n_demos):
        dx, dy = rng.uniform(-jitter, jitter, size=2)
        task.reset(start_xy=(centre[0] + dx, centre[1] + dy))
        for waypoint in (spec.cell_center(*cell) for cell in route[1:]):
            for _ in range(task.config.max_ticks_per_step):
                if task.done or math.dist(task.tool_xy, waypoint) < 0.02:
                    break
                k = expert_direction(task.tool_xy, waypoint)
                xs.append(task.features())
                ys.append(k)
                task.step(k)
        coverages.append(task.coverage)
    return np.array(xs), np.array(ys, dtype=np.int64), coverages


def behaviour_clone(
    policy: FlatPolicy, features: FloatArray, actions: NDArray[np.int64], epochs: int, lr: float
) -> float:
    """Full-batch cross-entropy fit; returns the final training accuracy."""
    x = torch.as_tensor(features, dtype=torch.float32)
    y = torch.as_tensor(actions, dtype=torch.int64)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    for _ in range(epochs):
        opt.zero_grad()
        loss = nn.functional.cross_entropy(policy(x), y)
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((policy(x).argmax(-1) == y).float().mean())


@dataclass
class FlatLog:
    """What a pretrained-COACH run did, episode by episode."""

    pretrained: list[FlatEpisodeMetrics] = field(default_factory=list)
    """Episodes of the behaviour-cloned policy before any feedback."""
    metrics: list[FlatEpisodeMetrics] = field(default_factory=list)
    feedback: list[FeedbackTally] = field(default_factory=list)
    bc_accuracy: float = 0.0
    demo_coverage: list[float] = field(default_factory=list)
    demo_samples: int = 0

    @property
    def coverage(self) -> list[float]:
        return [m.coverage for m in self.metrics]

    @property
    def feedback_nonzero(self) -> list[int]:
        return [t.nonzero for t in self.feedback]

    @property
    def pretrained_coverage(self) -> float:
        return float(np.mean([m.coverage for m in self.pretrained])) if self.pretrained else 0.0


class FlatCoach:
    """COACH on the flat policy's chunks, with a history for late feedback."""

    def __init__(self, policy: FlatPolicy, alpha: float, history: int = 8) -> None:
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0, got {alpha}")
        self.policy = policy
        self.alpha = alpha
        self._chunk_x: list[FloatArray] = []
        self._chunk_a: list[int] = []
        self.history: deque[tuple[int, torch.Tensor]] = deque(maxlen=history)

    def start_episode(self) -> None:
        self._chunk_x.clear()
        self._chunk_a.clear()
        self.history.clear()

    def record(self, features: FloatArray, action: int) -> None:
        self._chunk_x.append(features)
        self._chunk_a.append(action)

    def close_chunk(self, event_index: int) -> None:
        """An event ended the chunk: keep ∇ mean log π over it, for the event's feedback."""
        if not self._chunk_a:
            return
        grad = self.policy.mean_grad_log_prob(
            np.array(self._chunk_x), np.array(self._chunk_a, dtype=np.int64)
        )
        self.history.append((event_index, grad))
        self._chunk_x.clear()
        self._chunk_a.clear()

    def apply(self, feedback: int, event_index: int) -> None:
        """θ ← θ + α f ∇ mean log π of the chunk that ended with event `event_index`."""
        if feedback == 0:
            return
        for index, grad in self.history:
            if index == event_index:
                self.policy.add_to_parameters(self.alpha * feedback * grad)
                return


def run_flat_episode(
    task: FlatWipeTask,
    policy: FlatPolicy,
    rng: np.random.Generator,
    coach: FlatCoach | None = None,
    stream: DelayedFeedback | None = None,
) -> tuple[FlatEpisodeMetrics, FeedbackTally]:
    """One episode; with `coach` and `stream`, COACH-update on each judged event."""
    task.reset()
    if coach is not None:
        coach.start_episode()
    if stream is not None:
        stream.reset()
    tally = FeedbackTally()

    def apply(answer: tuple[int, int]) -> None:
        f, judged = answer
        tally.add(f)
        if coach is not None:
            coach.apply(f, judged)

    while not task.done:
        x = task.features()
        k = policy.sample(x, rng)
        if coach is not None:
            coach.record(x, k)
        event = task.step(k)
        if event is None or stream is None:
            continue
        if coach is not None:
            coach.close_chunk(event.step_index)
        answer = stream.observe(event, rng)
        if answer is not None:
            apply(answer)
    if stream is not None:
        for answer in stream.flush(rng):
            apply(answer)
    return task.metrics(), tally


def pretrain_flat(
    task: FlatWipeTask, cfg: FlatConfig, seed: int, rng: np.random.Generator, log: FlatLog
) -> FlatPolicy:
    """Behaviour-clone a fresh policy on `cfg.n_demos` expert serpentines."""
    policy = make_flat_policy(cfg.hidden, seed)
    x, y, coverages = collect_demos(task, cfg.n_demos, cfg.demo_jitter, rng, cfg.demo_fraction)
    log.bc_accuracy = behaviour_clone(policy, x, y, cfg.bc_epochs, cfg.bc_lr)
    log.demo_coverage = coverages
    log.demo_samples = len(y)
    return policy


def train_flat(
    task: FlatWipeTask,
    cfg: FlatConfig,
    seed: int,
    rng: np.random.Generator,
    teacher: FeedbackTeacher | None = None,
) -> tuple[FlatPolicy, FlatLog]:
    """Pretrain by behaviour cloning, measure the start, then COACH for `cfg.episodes`."""
    torch.set_num_threads(1)
    log = FlatLog()
    policy = pretrain_flat(task, cfg, seed, rng, log)
    for _ in range(cfg.eval_episodes):
        log.pretrained.append(run_flat_episode(task, policy, rng)[0])
    teacher = make_feedback_teacher(cfg.teacher) if teacher is None else teacher
    delay = getattr(teacher, "delay", 0)
    stream = DelayedFeedback(teacher, delay)
    coach = FlatCoach(policy, cfg.alpha, history=max(8, delay + 1))
    for _ in range(cfg.episodes):
        metrics, tally = run_flat_episode(task, policy, rng, coach, stream)
        log.metrics.append(metrics)
        log.feedback.append(tally)
    return policy, log
