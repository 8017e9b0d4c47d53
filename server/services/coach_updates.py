"""The COACH worker's logic: Eq 1 per feedback answer, then plan the next feedback step.

Each update runs inside the job's transaction: the new ModelVersion (naming its
answer, unique), the answer's applied_at, the next query it plans, and the job's
'done' commit together or not at all, so an update is applied exactly once.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.planner.coach import CoachConfig, coach_update
from core.planner.grid import GridSpec, GridWorld
from core.planner.policy import SoftmaxPolicy
from server.models import Answer, Job, ModelVersion, Query, StudySession, utcnow
from server.services import jobs
from server.services.job_keys import JobKey
from server.services.streams import seq_of, stream_budget
from server.services.studies import study_config
from server.services.versions import latest_version, new_version
from server.settings import Settings
from server.statuses import JobKind, JobOp, ModelKind, QueryKind, QueryStatus


def _grid(session: StudySession) -> tuple[GridSpec, int]:
    cfg = study_config(session.study)
    spec = GridSpec.for_desk(cfg.grid_rows, cfg.grid_cols)
    steps = cfg.episode_steps or 3 * spec.n_cells
    return spec, steps


def _coach_cfg(session: StudySession) -> CoachConfig:
    cfg = study_config(session.study)
    return CoachConfig(alpha=cfg.coach_alpha, trace_decay=cfg.coach_trace_decay)


def _plan(
    db: Session, session: StudySession, mv: ModelVersion, index: int, state: int
) -> Query | None:
    """Pick the move of feedback query `index` by sampling π_abstract(θ of `mv`) at `state`,
    and make that query: the pre-rendered speculative branch if there, else 'rendering'."""
    cfg = study_config(session.study)
    if index >= stream_budget(cfg.mode, QueryKind.FEEDBACK, cfg.budget):
        return None
    move = planned_move(session, SoftmaxPolicy.from_dict(mv.params["policy"]), index, state)
    seq = seq_of(cfg.mode, QueryKind.FEEDBACK, index)
    siblings = db.scalars(
        select(Query).where(Query.session_id == session.id, Query.seq == seq)
    ).all()
    chosen = None
    for q in siblings:
        if q.branch == move:
            chosen = q
        elif q.status == QueryStatus.SPECULATIVE:
            q.status = QueryStatus.DISCARDED
    now = utcnow()
    if chosen is None:
        chosen = Query(
            session_id=session.id,
            seq=seq,
            branch=move,
            kind=QueryKind.FEEDBACK,
            status=QueryStatus.RENDERING,
            model_version_id=mv.id,
            payload={"index": index},
            truth={},
        )
        db.add(chosen)
        db.flush()
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_branch(session.id, seq, move),
            {"op": JobOp.FEEDBACK, "index": index},
        )
        return chosen
    chosen.model_version_id = mv.id
    chosen.payload = {**chosen.payload, "planned_state": state}
    chosen.status = QueryStatus.READY
    chosen.ready_at = now
    db.flush()
    # The next step's state is known now: render its branches ahead of the answer.
    if index + 1 < stream_budget(cfg.mode, QueryKind.FEEDBACK, cfg.budget):
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_ahead(session.id, seq_of(cfg.mode, QueryKind.FEEDBACK, index + 1)),
            {"op": JobOp.FEEDBACK, "index": index + 1},
        )
    return chosen


def planned_move(session: StudySession, policy: SoftmaxPolicy, index: int, state: int) -> int:
    """The move feedback query `index` makes at `state` under `policy` (seeded per step,
    so the render worker can tell in advance which branch will be asked for)."""
    return policy.sample(state, np.random.default_rng([session.seed, 11, index]))


def _coach_step(
    session: StudySession, parent: ModelVersion, q: Query, feedback: int
) -> tuple[SoftmaxPolicy, np.ndarray]:
    """Eq 1 for `feedback` on feedback query `q`, from version `parent`: (policy, trace)."""
    cc = _coach_cfg(session)
    policy = SoftmaxPolicy.from_dict(parent.params["policy"])
    row = q.payload["row"]
    trace_list = parent.params.get("trace")
    trace = np.asarray(trace_list) if trace_list is not None else np.zeros_like(policy.theta)
    if q.payload["step_index"] == 0:
        trace = np.zeros_like(policy.theta)  # credit never crosses an episode boundary
    theta, trace = coach_update(
        policy.theta, trace, int(row["state"]), int(row["action"]), feedback, cc
    )
    policy.theta = theta
    return policy, trace


def likely_moves(
    db: Session, session: StudySession, prev: Query | None, index: int, state: int
) -> list[int]:
    """The moves `_plan` can pick for feedback query `index` (at `state`), likeliest first.

    Exactly the planned move when the answer to `prev` is applied or stored; else the
    move under each feedback the answer can carry (+1, 0, -1): at most three distinct
    moves, often one or two, never the fourth. Moves that more feedback values lead to
    come first, then the one of the feedback that `prev`'s visible outcome suggests
    (a step into an unwiped cell is mostly encouraged, a bump or a revisit discouraged).
    The render worker renders speculative branches in this order and no others."""
    mv = latest_version(db, session.id, ModelKind.COACH)
    if mv is None:
        return [0, 1, 2, 3]
    policy = SoftmaxPolicy.from_dict(mv.params["policy"])
    answer = (
        db.scalar(select(Answer).where(Answer.query_id == prev.id)) if prev is not None else None
    )
    if prev is None or (answer is not None and mv.answer_id == answer.id):
        return [int(planned_move(session, policy, index, state))]
    if answer is not None and answer.feedback is not None:
        known = _coach_step(session, mv, prev, answer.feedback)[0]
        return [int(planned_move(session, known, index, state))]
    votes: dict[int, int] = {}
    for f in _feedback_guesses(prev):
        pol = policy if f == 0 else _coach_step(session, mv, prev, f)[0]
        m = int(planned_move(session, pol, index, state))
        votes[m] = votes.get(m, 0) + 1
    return sorted(votes, key=lambda m: -votes[m])  # stable: ties keep the guess order


def _feedback_guesses(prev: Query) -> tuple[int, int, int]:
    """The feedback values in the order a teacher is likely to give them for `prev`."""
    step = (prev.truth or {}).get("step", {})
    if step.get("wall_bump") or step.get("revisit"):
        return (-1, 0, 1)
    if step.get("entered_unwiped"):
        return (1, 0, -1)
    return (0, 1, -1)


def next_state_after(session: StudySession, q: Query) -> int:
    """π_abstract's state for the step after feedback query `q`."""
    row = q.payload["row"]
    if row["done"]:
        spec, steps = _grid(session)
        return GridWorld(spec, (0, 0), steps).reset()
    return int(row["next_state"])


def coach_job(db: Session, job: Job, settings: Settings) -> None:
    session = db.get(StudySession, job.session_id)
    assert session is not None
    spec, steps = _grid(session)
    op = job.payload["op"]
    if op == JobOp.INIT:
        if latest_version(db, session.id, ModelKind.COACH) is not None:
            return
        n_states = GridWorld(spec, (0, 0), steps).n_states
        cc = _coach_cfg(session)
        policy = SoftmaxPolicy(n_states, temperature=cc.temperature)
        mv = new_version(
            db, session, ModelKind.COACH, None, None, params={"policy": policy.to_dict()}
        )
        _plan(db, session, mv, 0, GridWorld(spec, (0, 0), steps).reset())
        return
    answer = db.get(Answer, job.payload["answer_id"])
    assert answer is not None
    if db.scalar(select(ModelVersion.id).where(ModelVersion.answer_id == answer.id)):
        return  # applied already (a re-delivered job): exactly once
    q = db.get(Query, answer.query_id)
    assert q is not None and answer.feedback is not None
    parent = latest_version(db, session.id, ModelKind.COACH)
    assert parent is not None
    cc = _coach_cfg(session)
    policy, trace = _coach_step(session, parent, q, answer.feedback)
    row = q.payload["row"]
    params: dict[str, Any] = {"policy": policy.to_dict()}
    if cc.trace_decay > 0:
        params["trace"] = trace.tolist()
    mv = new_version(db, session, ModelKind.COACH, parent, answer, params=params)
    st = dict(session.state or {})
    st["current_coverage"] = row["after"]["coverage"]
    if row["done"]:
        st["coverage_by_episode"] = [*st.get("coverage_by_episode", []), row["after"]["coverage"]]
        st["episode"] = int(st.get("episode", 0)) + 1
        st["current_coverage"] = None
    session.state = st
    _plan(db, session, mv, int(q.payload["index"]) + 1, next_state_after(session, q))
