"""Known-answer queries: which answer is obvious, and which queries get which role."""

from __future__ import annotations

import numpy as np

from core.planner.grid import GridSpec, GridWorld, Move
from server.schemas import QualityConfig, StudyConfig
from server.services.known_answers import (
    catch_candidates,
    data_answered,
    feedback_plan,
    known_choice,
    known_moves,
    known_verdict,
    query_role,
    session_length,
)
from server.statuses import QueryKind, QueryRole

VALUES = [0.80, 0.81, 0.82, 0.83, 0.84, 0.85, 0.86]


def test_known_choice_is_the_shown_candidate_nearest_the_truth() -> None:
    assert known_choice(VALUES, [6, 1], 0.812) == 1
    assert known_choice(VALUES, [0, 2, 5], 0.849) == 2
    assert known_choice(VALUES, [1, 3], 0.82) is None  # equally near: no obvious answer


def test_catch_pairs_the_nearest_candidate_with_the_farthest() -> None:
    rng = np.random.default_rng(0)
    orders = set()
    for _ in range(20):
        shown = catch_candidates(VALUES, 0.812, 2, rng)
        assert sorted(shown) == [1, 6]
        orders.add(tuple(shown))
        assert known_choice(VALUES, shown, 0.812) == shown.index(1)
    assert len(orders) == 2  # the right clip is not always on one side
    assert sorted(catch_candidates(VALUES, 0.86, 3, rng)) == [0, 1, 6]


def test_feedback_verdicts_only_for_wall_bumps_and_unwiped_cells() -> None:
    assert known_verdict(wall_bump=True, entered_unwiped=False) == -1
    assert known_verdict(wall_bump=False, entered_unwiped=True) == 1
    assert known_verdict(wall_bump=False, entered_unwiped=False) is None  # a revisit


def test_known_moves_match_the_grid_world() -> None:
    spec = GridSpec.for_desk(3, 3)
    world = GridWorld(spec, (0, 0), 20)
    state = world.reset()
    # From the corner (0, 0): DOWN and RIGHT bump a wall, UP and LEFT enter unwiped cells.
    assert sorted(known_moves(spec, state)) == [0, 1, 2, 3]
    world.step(Move.UP)
    world.step(Move.DOWN)
    state = world.state_index()
    # Back on (0, 0) with (1, 0) wiped: UP would revisit, so it has no obvious verdict.
    assert Move.UP not in known_moves(spec, state)
    for move in known_moves(spec, state):
        w = GridWorld(spec, (0, 0), 20)
        w.reset()
        w.step(Move.UP)
        w.step(Move.DOWN)
        tr = w.step(Move(move))
        assert known_verdict(tr.wall_bump, tr.entered_unwiped) is not None


def _cfg(**quality: object) -> StudyConfig:
    return StudyConfig(
        task="wipe", mode="preference", budget=30, quality=QualityConfig.model_validate(quality)
    )


def test_roles_follow_the_study_rates() -> None:
    cfg = _cfg(catch_rate=0.2, repeat_rate=0.1, practice_preference=2)
    roles = [query_role(cfg, 5, QueryKind.PREFERENCE, i, can_repeat=i > 3) for i in range(2000)]
    assert roles[:2] == [QueryRole.PRACTICE, QueryRole.PRACTICE]
    later = roles[4:]
    assert abs(later.count(QueryRole.CATCH) / len(later) - 0.2) < 0.03
    assert abs(later.count(QueryRole.REPEAT) / len(later) - 0.1) < 0.03
    assert QueryRole.REPEAT not in roles[:4]  # nothing to repeat yet
    assert query_role(_cfg(), 5, QueryKind.PREFERENCE, 7) == QueryRole.LEARN


def test_practice_extends_the_session_but_not_the_budget() -> None:
    cfg = StudyConfig(
        task="wipe",
        mode="both",
        budget=10,
        quality=QualityConfig(practice_feedback=2, practice_preference=2),
    )
    assert session_length(cfg) == 14
    assert [data_answered(cfg, n) for n in (0, 3, 4, 9)] == [0, 0, 0, 5]


def test_catch_steps_make_a_move_with_an_obvious_verdict() -> None:
    spec = GridSpec.for_desk(3, 3)
    state = GridWorld(spec, (0, 0), 20).reset()
    cfg = StudyConfig(task="wipe", budget=40, quality=QualityConfig(catch_rate=0.5))
    plans = [feedback_plan(cfg, 3, spec, i, state) for i in range(40)]
    catches = [move for role, move in plans if role == QueryRole.CATCH]
    assert 10 < len(catches) < 30
    assert all(m in known_moves(spec, state) for m in catches)
    assert all(move is None for role, move in plans if role == QueryRole.LEARN)
