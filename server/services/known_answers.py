"""Known-answer queries in a session's streams: practice, catch and repeat (docs/quality.md).

The world is simulated, so the server knows what a careful person answers: the clip of
the candidate nearest the session's true φ, or -1 for a wall bump and +1 for a step into
an unwiped cell. A catch query is built so that this answer is obvious (the nearest and
the farthest candidates; a move whose verdict the grid alone decides); a practice query
is the same, shown first, with its answer and why, and not counted toward the budget; a
repeat re-shows an earlier preference's clips. Roles are drawn per query from the
session's seed, so the planner and the render worker's look-ahead agree on them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from core.planner.grid import N_NEIGHBOUR_MASKS, GridSpec, Move
from server.models import Answer, Query, StudySession
from server.payloads import FeedbackTruth, PreferenceTruth
from server.schemas import PracticeView, StudyConfig
from server.services.streams import kinds
from server.services.studies import candidate_values, study_config
from server.statuses import QueryKind, QueryRole

ROLE_SALT = 17
"""Seeds the role draw, apart from the planner's (11) and the proposals' (13) streams."""
CATCH_CLIP_SALT = 19
CATCH_POOL = 4
"""Catch clips cycle through this many seeds per study, so sessions of a study with a
fixed true φ see identical catch clips: the shared units Krippendorff's α is read on."""


def practice_count(cfg: StudyConfig, kind: QueryKind) -> int:
    q = cfg.quality
    return q.practice_feedback if kind == QueryKind.FEEDBACK else q.practice_preference


def total_practice(cfg: StudyConfig) -> int:
    return sum(practice_count(cfg, k) for k in kinds(cfg.mode))


def session_length(cfg: StudyConfig) -> int:
    """Queries a session holds: the budget plus the practice queries it opens with (the
    streams interleave practice first, so `streams.stream_budget` of this is per kind)."""
    return cfg.budget + total_practice(cfg)


def data_answered(cfg: StudyConfig, answered: int) -> int:
    """Answers that count toward the budget: practice queries come first in every mode."""
    return answered - min(answered, total_practice(cfg))


def query_role(
    cfg: StudyConfig, seed: int, kind: QueryKind, index: int, can_repeat: bool = False
) -> QueryRole:
    """The role of query `index` of stream `kind`: practice first, then catch and repeat
    at the study's rates (repeat only for preferences, and only once one can be)."""
    if index < practice_count(cfg, kind):
        return QueryRole.PRACTICE
    q = cfg.quality
    code = 0 if kind == QueryKind.FEEDBACK else 1
    u = float(np.random.default_rng([seed, ROLE_SALT, code, index]).random())
    if u < q.catch_rate:
        return QueryRole.CATCH
    if can_repeat and kind == QueryKind.PREFERENCE and u < q.catch_rate + q.repeat_rate:
        return QueryRole.REPEAT
    return QueryRole.LEARN


# -- preferences ------------------------------------------------------------------------------


def known_choice(values: Sequence[float], shown: Sequence[int], true_phi: float) -> int | None:
    """Position of the shown candidate nearest the true φ; None when two are equally near."""
    gaps = np.abs(np.asarray(values, dtype=np.float64)[list(shown)] - true_phi)
    best = np.flatnonzero(np.isclose(gaps, gaps.min(), rtol=0.0, atol=1e-12))
    return int(best[0]) if best.size == 1 else None


def catch_candidates(
    values: Sequence[float], true_phi: float, n: int, rng: np.random.Generator
) -> list[int]:
    """The candidate nearest the true φ and the n - 1 farthest from it, in an order drawn
    from `rng`: clips far apart, whose right answer a careful person cannot miss."""
    v = np.asarray(values, dtype=np.float64)
    nearest = int(np.argmin(np.abs(v - true_phi)))
    by_distance = np.argsort(-np.abs(v - v[nearest]), kind="stable")
    chosen = [nearest, *(int(i) for i in by_distance if i != nearest)][:n]
    return [chosen[i] for i in rng.permutation(n)]


def catch_clip_seed(cfg: StudyConfig, catch_number: int) -> int:
    """A catch clip's seed, from the study (not the session): see `CATCH_POOL`."""
    rng = np.random.default_rng([cfg.seed or 0, CATCH_CLIP_SALT, catch_number % CATCH_POOL])
    return int(rng.integers(2**31 - 1))


def preference_explanation(task: str, position: int) -> str:
    """Why practice clip `position` is the right answer (what a person sees in it)."""
    what = (
        "keeps the sponge on the desk with a steady, gentle press"
        if task == "wipe"
        else "brings the cube closest to the target"
    )
    return f"Clip {position + 1} {what}: the arm there knows the world best."


# -- feedback steps ---------------------------------------------------------------------------


def known_verdict(wall_bump: bool, entered_unwiped: bool) -> int | None:
    """-1 for a bump into the desk's edge, +1 for a step onto an unwiped cell, else None
    (a revisit may be the way to an unwiped cell: no verdict is obvious)."""
    if wall_bump:
        return -1
    if entered_unwiped:
        return 1
    return None


def known_moves(spec: GridSpec, state: int) -> list[int]:
    """Moves from π_abstract's `state` whose verdict the grid decides: into a wall, or
    into an unwiped neighbour (state = cell * 16 + mask of wiped-or-wall neighbours)."""
    cell, mask = divmod(state, N_NEIGHBOUR_MASKS)
    r, c = divmod(cell, spec.cols)
    out = []
    for move in Move:
        dr, dc = move.delta
        if not spec.contains(r + dr, c + dc) or not mask >> move & 1:
            out.append(int(move))
    return out


def feedback_plan(
    cfg: StudyConfig, seed: int, spec: GridSpec, index: int, state: int
) -> tuple[QueryRole, int | None]:
    """The role of feedback query `index` at `state` and, for practice and catch steps,
    the move it makes (one with an obvious verdict); None: the policy picks the move."""
    role = query_role(cfg, seed, QueryKind.FEEDBACK, index)
    if role == QueryRole.LEARN:
        return role, None
    moves = known_moves(spec, state)
    if not moves:  # every neighbour wiped: no obvious step here, so a plain one
        return QueryRole.LEARN, None
    rng = np.random.default_rng([seed, ROLE_SALT, 2, index])
    return role, moves[int(rng.integers(len(moves)))]


def feedback_explanation(verdict: int) -> str:
    if verdict < 0:
        return "The arm bumped into the edge of the desk and stayed put: a bad move (-1)."
    return "The sponge moved onto a cell that was not wiped yet: a good move (+1)."


# -- scoring ----------------------------------------------------------------------------------


def expected_answer(q: Query, values: Sequence[float], true_phi: float | None) -> int | None:
    """What a careful person answers to `q`: the position of the clip to choose
    (preference) or the verdict (feedback); None when no answer is obvious or `q` is
    not rendered yet."""
    if q.kind == QueryKind.FEEDBACK:
        step = FeedbackTruth.model_validate(q.truth or {}).step
        return None if step is None else known_verdict(step.wall_bump, step.entered_unwiped)
    if true_phi is None:
        return None
    return known_choice(values, PreferenceTruth.model_validate(q.truth).shown, true_phi)


def answered_as_expected(q: Query, a: Answer, expected: int) -> bool:
    """Whether answer `a` gives `expected` (a tie or a can't-tell never does)."""
    got = a.feedback if q.kind == QueryKind.FEEDBACK else a.choice
    return got == expected


def practice_view(q: Query, session: StudySession) -> PracticeView:
    """The answer the page confirms or corrects after a practice query, and why."""
    cfg = study_config(session.study)
    expected = expected_answer(q, candidate_values(cfg), session.true_phi)
    if q.kind == QueryKind.FEEDBACK:
        if expected is None:  # the arm missed its cell: the step shows no obvious verdict
            return PracticeView(explanation="This step shows no clear good or bad move.")
        return PracticeView(expected_feedback=expected, explanation=feedback_explanation(expected))
    if expected is None or expected >= len(q.clips):
        return PracticeView(explanation="These clips look alike: either answer is fine.")
    return PracticeView(
        expected_clip_id=q.clips[expected].id,
        explanation=preference_explanation(cfg.task, expected),
    )
