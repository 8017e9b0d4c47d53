"""Pretrained COACH (flat baseline): features, events, BC, the COACH step, a short run."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from core.envs import SAFE_MAX_FORCE
from core.humans.feedback import ScriptedFeedbackTeacher
from core.planner.abstract_env import AbstractEnvConfig
from core.planner.flat_baseline import (
    DIRECTIONS,
    FlatCoach,
    FlatConfig,
    FlatWipeTask,
    behaviour_clone,
    collect_demos,
    flat_features,
    make_flat_policy,
    serpentine,
    train_flat,
)
from core.planner.grid import GridSpec, Move

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def task() -> FlatWipeTask:
    return FlatWipeTask()


def test_directions_are_unit_and_cover_the_compass() -> None:
    np.testing.assert_allclose(np.linalg.norm(DIRECTIONS, axis=1), 1.0)
    np.testing.assert_allclose(DIRECTIONS[0], [1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(DIRECTIONS[2], [0.0, 1.0], atol=1e-12)


def test_features_scale_xy_and_carry_the_neighbour_mask() -> None:
    spec = GridSpec.for_desk(4, 4)
    x = flat_features(spec, spec.cell_center(0, 0), wiped=1)
    np.testing.assert_allclose(x[:2], [-0.75, -0.75])
    walls = {Move.DOWN, Move.RIGHT}
    assert [bool(b) for b in x[2:]] == [m in walls for m in Move]
    wiped_up = 1 | 1 << spec.index(1, 0)
    assert flat_features(spec, spec.cell_center(0, 0), wiped_up)[2 + Move.UP] == 1


def test_serpentine_visits_every_cell_once_by_neighbour_steps() -> None:
    spec = GridSpec.for_desk(3, 4)
    route = serpentine(spec)
    assert len(route) == len(set(route)) == 12 and route[0] == (0, 0)
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in itertools.pairwise(route))


def test_sliding_into_a_new_cell_and_pushing_at_the_edge_are_events(task: FlatWipeTask) -> None:
    task.reset(seed=0)
    events = []
    for _ in range(30):
        event = task.step(2)  # +y: from (0, 0) into (0, 1)
        if event is not None:
            events.append(event)
            break
    assert events and events[0].entered_unwiped and task.cell == (0, 1)
    bumps = [task.step(6) for _ in range(40)]  # -y, back over (0, 0), then at the edge
    kinds = [(e.entered_unwiped, e.revisit, e.wall_bump) for e in bumps if e is not None]
    assert kinds[0] == (False, True, False)  # re-entering the wiped start cell
    assert kinds.count((False, False, True)) == 1  # one bump per push against the edge
    m = task.metrics()
    assert m.coverage == 2 / 16 and m.wall_bumps == 1 and m.max_contact_force < SAFE_MAX_FORCE


def test_a_stall_of_one_step_length_is_judged_as_a_revisit() -> None:
    task = FlatWipeTask(ticks_per_event=5)
    task.reset(seed=0)
    outcomes = [task.step(6) for _ in range(20)]  # -y: ~8 ticks to the edge, then pushing
    events = [e for e in outcomes if e is not None]
    assert sum(e.wall_bump for e in events) == 1 and events[0].revisit
    assert all(e.revisit for e in events if not e.wall_bump) and len(events) >= 4
    assert task.cell == (0, 0) and task.coverage == 1 / 16


def test_demos_are_limited_and_bc_fits_them(task: FlatWipeTask) -> None:
    x, y, coverage = collect_demos(task, 1, 0.0, np.random.default_rng(0), fraction=0.5)
    assert coverage == [0.5] and len(x) == len(y) > 50
    policy = make_flat_policy(32, seed=0)
    assert behaviour_clone(policy, x, y, epochs=200, lr=1e-2) > 0.95
    with pytest.raises(ValueError, match="fraction"):
        collect_demos(task, 1, 0.0, np.random.default_rng(0), fraction=0.0)


def test_flat_coach_step_moves_log_prob_with_the_feedback_sign() -> None:
    policy = make_flat_policy(16, seed=0)
    feats = np.tile(np.array([0.1, -0.2, 0, 1, 0, 1.0]), (3, 1))
    actions = np.array([3, 3, 3])
    before = np.log(policy.probs(feats[0])[3])
    coach = FlatCoach(policy, alpha=0.5)
    for f in feats:
        coach.record(f, 3)
    coach.close_chunk(event_index=0)
    params = [p.detach().clone() for p in policy.parameters()]
    coach.apply(0, 0)  # f = 0 leaves θ unchanged
    assert all(torch.equal(a, b) for a, b in zip(params, policy.parameters(), strict=True))
    coach.apply(1, 0)
    up = np.log(policy.probs(feats[0])[3])
    assert up > before
    grad = policy.mean_grad_log_prob(feats, actions)
    assert grad.shape == (sum(p.numel() for p in policy.parameters()),)
    coach.apply(-1, 0)
    coach.apply(-1, 0)
    assert np.log(policy.probs(feats[0])[3]) < up
    with pytest.raises(ValueError, match="alpha"):
        FlatCoach(policy, alpha=0.0)


def test_short_pretrained_coach_run_keeps_the_contact_safe() -> None:
    task = FlatWipeTask(AbstractEnvConfig(rows=2, cols=2))
    cfg = FlatConfig(hidden=16, n_demos=1, bc_epochs=100, episodes=2, eval_episodes=1)
    _, log = train_flat(task, cfg, seed=0, rng=np.random.default_rng(0))
    assert log.demo_samples > 0 and len(log.pretrained) == 1 and len(log.metrics) == 2
    assert all(t.total == m.events for t, m in zip(log.feedback, log.metrics, strict=True))
    for m in log.pretrained + log.metrics:
        assert 0.25 <= m.coverage <= 1.0 and m.events <= task.max_events
        assert m.max_contact_force < SAFE_MAX_FORCE and m.in_band_fraction > 0.99


def test_delayed_teacher_feedback_reaches_the_flat_learner() -> None:
    task = FlatWipeTask(AbstractEnvConfig(rows=2, cols=2))
    cfg = FlatConfig(hidden=16, n_demos=1, bc_epochs=50, episodes=1, eval_episodes=0)
    late = ScriptedFeedbackTeacher(delay=3)
    _, log = train_flat(task, cfg, seed=0, rng=np.random.default_rng(0), teacher=late)
    assert log.feedback[0].total == log.metrics[0].events
