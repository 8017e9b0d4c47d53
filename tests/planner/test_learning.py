"""COACH teaches π_abstract to wipe a 4x4 grid from scripted feedback alone (no physics)."""

from __future__ import annotations

import numpy as np

from core.planner.coach import CoachConfig, CoachLearner
from core.planner.grid import GridSpec, GridTransition, GridWorld, Move

EPISODES = 30
SEEDS = range(5)


def teacher(tr: GridTransition) -> int:
    """+1 for entering an unwiped cell, -1 for a revisit or wall bump, 0 otherwise."""
    if tr.entered_unwiped:
        return 1
    return -1 if tr.revisit or tr.wall_bump else 0


def train(seed: int, learn: bool = True) -> tuple[list[float], dict[int, int]]:
    """Coverage per episode and feedback counts for one seed of COACH training."""
    rng = np.random.default_rng(seed)
    world = GridWorld(GridSpec.for_desk(4, 4))
    learner = CoachLearner.fresh(world.n_states, CoachConfig())
    coverage, counts = [], {-1: 0, 0: 0, 1: 0}
    for _ in range(EPISODES):
        s = world.reset()
        learner.start_episode()
        while not world.done:
            a = learner.policy.sample(s, rng)
            f = teacher(world.step(Move(a)))
            counts[f] += 1
            if learn:
                learner.update(s, a, f)
            s = world.state_index()
        coverage.append(world.metrics().coverage)
    return coverage, counts


def test_coach_learns_to_cover_a_4x4_grid() -> None:
    late = {seed: float(np.mean(train(seed)[0][-10:])) for seed in SEEDS}
    untrained = np.mean([np.mean(train(seed, learn=False)[0][-10:]) for seed in SEEDS])
    assert np.mean(list(late.values())) >= 0.9, late
    assert min(late.values()) >= 0.85, late
    assert np.mean(list(late.values())) > untrained + 0.1, (late, untrained)
