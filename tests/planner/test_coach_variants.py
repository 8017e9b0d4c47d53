"""COACH variants (CoachConfig options): hand-computed steps, features, bounds, replay."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core.planner.coach import (
    COACH_VARIANTS,
    DEFAULT_ONLINE_VARIANT,
    CoachConfig,
    CoachLearner,
    coach_step,
    coach_update,
    coach_variant,
)
from core.planner.grid import GridSpec, GridWorld, Move
from core.planner.policy import GridFeatures, SoftmaxPolicy


def test_coach_step_with_defaults_is_eq1() -> None:
    rng = np.random.default_rng(0)
    theta, trace = rng.normal(size=(5, 4)), rng.normal(size=(5, 4))
    cfg = CoachConfig(trace_decay=0.5)
    want_theta, want_trace = coach_update(theta, trace, 2, 1, -1, cfg)
    got, got_trace = coach_step(SoftmaxPolicy(5, theta=theta), trace.reshape(-1), 2, 1, -1, cfg)
    np.testing.assert_allclose(got.theta, want_theta)
    np.testing.assert_allclose(got_trace, want_trace.reshape(-1))


def test_a_minus_one_moves_a_near_certain_action_under_the_natural_step() -> None:
    theta = np.zeros((1, 4))
    theta[0, 0] = 5.0
    p = np.exp(5.0) / (np.exp(5.0) + 3)  # π(0|0) ≈ 0.980
    plain, _ = coach_update(theta, np.zeros_like(theta), 0, 0, -1, CoachConfig(alpha=1.0))
    assert plain[0, 0] == pytest.approx(5.0 - (1 - p))  # Eq 1: barely moves (0.020)
    nat = CoachConfig(alpha=1.0, natural=True)
    natural, _ = coach_update(theta, np.zeros_like(theta), 0, 0, -1, nat)
    assert natural[0, 0] == pytest.approx(5.0 - 1 / p)  # the natural step: ≈ α
    np.testing.assert_array_equal(natural[0, 1:], 0.0)  # only the chosen logit moves
    logit = replace(nat, natural_clip=1.0)
    capped, _ = coach_update(theta, np.zeros_like(theta), 0, 1, 1, logit)
    assert capped[0, 1] == pytest.approx(1.0)  # a rare action's +1: α, not α/π
    bounded, _ = coach_update(theta, np.zeros_like(theta), 0, 0, 1, replace(logit, bound=5.0))
    assert bounded[0, 0] == 5.0


def test_features_say_which_neighbours_are_wiped_or_walls() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    world.reset()
    world.step(Move.UP)  # (1, 0); (0, 0) below is wiped
    feats = GridFeatures(4, 4)
    phi = feats.table[world.state_index()]
    assert tuple(phi[Move.DOWN]) == (1.0, 0.0)  # wiped
    assert tuple(phi[Move.RIGHT]) == (0.0, 1.0)  # c - 1 < 0: a wall
    assert tuple(phi[Move.UP]) == (0.0, 0.0) and tuple(phi[Move.LEFT]) == (0.0, 0.0)


def test_one_wall_verdict_counts_in_every_cell_with_features() -> None:
    cfg = coach_variant("logit_features_bounded")  # walls allowed: on_desk would mask them
    world = GridWorld(GridSpec.for_desk(4, 4))
    policy = cfg.policy(world.n_states, 4, 4)
    s0 = world.reset()  # (0, 0): DOWN is a wall
    other = world.spec.index(0, 2) * 16 + 0b0010  # (0, 2), only its DOWN wall set
    before = policy.probs(other)[Move.DOWN]
    policy, _ = coach_step(policy, np.zeros(policy.n_params), s0, Move.DOWN, -1, cfg)
    assert policy.w[1] == pytest.approx(-cfg.alpha)  # the wall weight: exactly -α
    assert policy.probs(other)[Move.DOWN] < before / 2  # a state never visited
    tab = SoftmaxPolicy(world.n_states)
    tab2, _ = coach_step(tab, np.zeros(tab.n_params), s0, Move.DOWN, -1, COACH_VARIANTS["coach"])
    assert tab2.probs(other)[Move.DOWN] == pytest.approx(0.25)  # tabular: no transfer


def test_feature_policy_round_trips_through_its_dict() -> None:
    cfg = coach_variant(DEFAULT_ONLINE_VARIANT)
    policy = cfg.policy(256, 4, 4)
    policy, _ = coach_step(policy, np.zeros(policy.n_params), 0, 1, -1, cfg)
    back = SoftmaxPolicy.from_dict(policy.to_dict())
    np.testing.assert_allclose(back.w, policy.w)
    np.testing.assert_allclose(back.probs(0), policy.probs(0))
    assert SoftmaxPolicy.from_dict(SoftmaxPolicy(3).to_dict()).features is None


def test_replay_reapplies_the_previous_verdicts() -> None:
    cfg = CoachConfig(alpha=1.0, natural=True, natural_clip=1.0, replay=2)
    learner = CoachLearner(SoftmaxPolicy(4), cfg)
    learner.update(0, 1, 1)
    assert learner.theta[0, 1] == pytest.approx(1.0)  # nothing to replay yet
    learner.update(2, 3, -1)
    assert learner.theta[0, 1] == pytest.approx(2.0)  # (0, 1, +1) replayed once
    assert learner.theta[2, 3] == pytest.approx(-1.0)


def test_unknown_variant_and_features_without_grid_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown COACH variant"):
        coach_variant("nope")
    with pytest.raises(ValueError, match="features"):
        CoachLearner.fresh(256, coach_variant(DEFAULT_ONLINE_VARIANT))
    with pytest.raises(ValueError, match="coach_step"):
        coach_update(np.zeros((2, 4)), np.zeros((2, 4)), 0, 0, 1, CoachConfig(features=True))


def test_on_desk_gives_moves_into_a_wall_probability_zero() -> None:
    cfg = coach_variant(DEFAULT_ONLINE_VARIANT)
    assert cfg.on_desk
    world = GridWorld(GridSpec.for_desk(4, 4))
    policy = cfg.policy(world.n_states, 4, 4)
    corner = world.reset()  # (0, 0): DOWN and RIGHT (c - 1 < 0) are walls, see above
    walls = policy.features.table[corner, :, 1] > 0  # type: ignore[union-attr]
    assert walls.sum() == 2
    p = policy.probs(corner)
    assert (p[walls] == 0).all() and p[~walls] == pytest.approx([0.5, 0.5])
    assert not walls[policy.greedy(corner)]
    # A +1 on a legal move and a -1 on the other keep the walls at zero, and the
    # dict a server stores keeps the mask.
    legal = np.flatnonzero(~walls)
    policy, _ = coach_step(policy, np.zeros(policy.n_params), corner, int(legal[0]), 1, cfg)
    policy, _ = coach_step(policy, np.zeros(policy.n_params), corner, int(legal[1]), -1, cfg)
    back = SoftmaxPolicy.from_dict(policy.to_dict())
    assert back.on_desk and (back.probs(corner)[walls] == 0).all()
    np.testing.assert_allclose(back.probs(corner), policy.probs(corner))
    rng = np.random.default_rng(0)
    assert not any(walls[back.sample(corner, rng)] for _ in range(200))


def test_on_desk_needs_features_and_a_one_cell_desk_keeps_its_moves() -> None:
    with pytest.raises(ValueError, match="on_desk needs features"):
        CoachConfig(on_desk=True)
    with pytest.raises(ValueError, match="on_desk needs the grid"):
        SoftmaxPolicy(4, on_desk=True)
    one = SoftmaxPolicy(16, features=GridFeatures(1, 1), on_desk=True)
    assert one.probs(0) == pytest.approx([0.25] * 4)  # every move bumps: none is masked
