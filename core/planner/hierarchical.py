"""Training π_abstract with COACH while the real control stack executes every step.

The hierarchical method of the paper (§4.1, §5.2): a tabular softmax π_abstract
over grid moves, updated by Eq 1 from a simulated teacher's f on each planner
step; each step's goal is carried out by the low-level controller in MuJoCo.

Delayed feedback is credited to the step it judges (`CoachLearner.update_delayed`
with the attributed step index), which is what a server does with stored rows
that name their step; with `credit_latest=True` it is credited to the latest step
instead, and only the eligibility trace λ can repair that.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.humans.base import FeedbackTeacher
from core.humans.feedback import DelayedFeedback
from core.humans.registry import make_feedback_teacher
from core.planner.abstract_env import AbstractEnv, AbstractEpisodeMetrics, FeedbackTally
from core.planner.coach import CoachConfig, CoachLearner
from core.planner.grid import Move


@dataclass(frozen=True)
class HierarchicalConfig:
    """Hyper-parameters of one hierarchical COACH training run."""

    episodes: int = 30
    """Episodes of the abstract MDP (each is up to 3·R·C planner steps)."""
    coach: CoachConfig = field(default_factory=CoachConfig)
    """COACH step size α, trace λ and softmax temperature (Eq 1)."""
    teacher: str = "perfect"
    """Feedback teacher spec for `core.humans.make_feedback_teacher` ("mistake:0.1", ...)."""
    credit_latest: bool = False
    """Credit late feedback to the latest step rather than the one it judges."""
    learn: bool = True
    """False runs the same loop with no COACH updates: the untrained (uniform) reference."""


@dataclass
class TrainingLog:
    """Per-episode record of a run: what Fig 4a plots and what feedback it took."""

    metrics: list[AbstractEpisodeMetrics] = field(default_factory=list)
    feedback: list[FeedbackTally] = field(default_factory=list)
    """Feedback per episode; `nonzero` is what a person actually had to press."""
    max_wall_runs: list[int] = field(default_factory=list)
    """Per episode, the longest run of consecutive wall bumps."""

    @property
    def coverage(self) -> list[float]:
        return [m.coverage for m in self.metrics]

    @property
    def feedback_nonzero(self) -> list[int]:
        return [t.nonzero for t in self.feedback]


def run_episode(
    aenv: AbstractEnv,
    learner: CoachLearner,
    stream: DelayedFeedback,
    rng: np.random.Generator,
    credit_latest: bool = False,
    seed: int | None = None,
    learn: bool = True,
) -> tuple[AbstractEpisodeMetrics, FeedbackTally]:
    """One episode of planning, execution and COACH; returns (metrics, feedback given)."""
    state = aenv.reset(seed=seed)
    learner.start_episode()
    stream.reset()
    tally = FeedbackTally()
    tally_run = [0, 0]  # current and longest run of consecutive wall bumps

    def apply(answer: tuple[int, int], latest: int) -> None:
        f, judged = answer
        tally.add(f)
        steps_back = 0 if credit_latest else latest - judged
        if learn:
            learner.update_delayed(f, min(steps_back, len(learner.history) - 1))

    while not aenv.done:
        action = learner.policy.sample(state, rng)
        step = aenv.step(Move(action))
        tally_run[0] = tally_run[0] + 1 if step.transition.wall_bump else 0
        tally_run[1] = max(tally_run)
        learner.update(state, action, 0)  # records the step and its trace; f comes next
        answer = stream.observe(step.outcome, rng)
        if answer is not None:
            apply(answer, step.step_index)
        state = step.next_state
    latest = aenv.world.steps - 1
    for answer in stream.flush(rng):
        apply(answer, latest)
    tally.max_wall_run = tally_run[1]
    return aenv.metrics(), tally


def train_hierarchical(
    aenv: AbstractEnv,
    cfg: HierarchicalConfig,
    rng: np.random.Generator,
    teacher: FeedbackTeacher | None = None,
    learner: CoachLearner | None = None,
) -> tuple[CoachLearner, TrainingLog]:
    """COACH-train π_abstract for `cfg.episodes` episodes on `aenv`."""
    spec_teacher = make_feedback_teacher(cfg.teacher)
    teacher = spec_teacher if teacher is None else teacher
    delay = getattr(teacher, "delay", 0)
    stream = DelayedFeedback(teacher, delay)
    if learner is None:
        spec = aenv.world.spec
        policy = cfg.coach.policy(aenv.n_states, spec.rows, spec.cols)
        learner = CoachLearner(policy, cfg.coach, history=max(8, delay + 1))
    log = TrainingLog()
    for _ in range(cfg.episodes):
        metrics, tally = run_episode(aenv, learner, stream, rng, cfg.credit_latest, learn=cfg.learn)
        log.metrics.append(metrics)
        log.feedback.append(tally)
        log.max_wall_runs.append(tally.max_wall_run)
    return learner, log
