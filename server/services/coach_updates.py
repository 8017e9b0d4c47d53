"""The COACH worker's logic: one COACH step per feedback answer, then plan the next step.

The study's `coach_variant` picks the update (core.planner.coach.COACH_VARIANTS; by
default core's DEFAULT_ONLINE_VARIANT, 'coach' is the paper's Eq 1, 'untrained' and
'untrained_on_desk' apply none) and π_abstract's parameterisation; `coach_alpha` (when set) and
`coach_trace_decay` override the variant's.

Each update runs inside the job's transaction: the new ModelVersion (naming its
answer, unique), the answer's applied_at, the next query it plans, and the job's
'done' commit together or not at all, so an update is applied exactly once.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.planner.coach import CoachConfig, coach_step, online_variant
from core.planner.grid import GridSpec, GridWorld
from core.planner.policy import SoftmaxPolicy
from server.models import Answer, Job, ModelVersion, Query, StudySession, utcnow
from server.payloads import (
    AnswerJob,
    CoachParams,
    FeedbackPayload,
    FeedbackPlan,
    FeedbackRenderJob,
    FeedbackTruth,
    SessionState,
    StepRow,
    update_job,
)
from server.services import jobs
from server.services.job_keys import JobKey
from server.services.known_answers import feedback_plan, session_length
from server.services.streams import seq_of, stream_budget
from server.services.studies import episode_steps, study_config
from server.services.versions import latest_version, new_version
from server.settings import Settings
from server.statuses import (
    JobKind,
    JobOp,
    ModelKind,
    QueryKind,
    QueryRole,
    QueryStatus,
    SessionStatus,
)


def _grid(session: StudySession) -> tuple[GridSpec, int]:
    cfg = study_config(session.study)
    return GridSpec.for_desk(cfg.grid_rows, cfg.grid_cols), episode_steps(cfg)


def _coach_cfg(session: StudySession) -> CoachConfig:
    """The study's COACH: its variant, with the study's α (if set) and trace decay λ."""
    cfg = study_config(session.study)
    base, _ = online_variant(cfg.coach_variant)
    alpha = base.alpha if cfg.coach_alpha is None else cfg.coach_alpha
    return replace(base, alpha=alpha, trace_decay=cfg.coach_trace_decay)


def _learns(session: StudySession) -> bool:
    return online_variant(study_config(session.study).coach_variant)[1]


def _plan(
    db: Session, session: StudySession, mv: ModelVersion, index: int, state: int
) -> Query | None:
    """Pick the move of feedback query `index` by sampling π_abstract(θ of `mv`) at `state`,
    and make that query: the pre-rendered speculative branch if there, else 'rendering'.
    A practice or catch step makes the move `known_answers.feedback_plan` picks instead."""
    cfg = study_config(session.study)
    length = session_length(cfg)
    if index >= stream_budget(cfg.mode, QueryKind.FEEDBACK, length):
        return None
    move = planned_move(session, _policy(mv), index, state)
    role = feedback_plan(cfg, session.seed, _grid(session)[0], index, state)[0]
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
            role=role,
            model_version_id=mv.id,
            payload=FeedbackPlan(index=index).dump(),
            truth=FeedbackTruth().dump(),
        )
        db.add(chosen)
        db.flush()
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_branch(session.id, seq, move),
            FeedbackRenderJob(op=JobOp.FEEDBACK, index=index).dump(),
        )
        return chosen
    chosen.model_version_id = mv.id
    chosen.role = role
    payload = FeedbackPayload.model_validate(chosen.payload)
    payload.planned_state = state
    chosen.payload = payload.dump()
    chosen.status = QueryStatus.READY
    chosen.ready_at = now
    db.flush()
    # The next step's state is known now: render its branches ahead of the answer.
    if index + 1 < stream_budget(cfg.mode, QueryKind.FEEDBACK, length):
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_ahead(session.id, seq_of(cfg.mode, QueryKind.FEEDBACK, index + 1)),
            FeedbackRenderJob(op=JobOp.FEEDBACK, index=index + 1).dump(),
        )
    return chosen


def planned_move(session: StudySession, policy: SoftmaxPolicy, index: int, state: int) -> int:
    """The move feedback query `index` makes at `state` under `policy` (seeded per step,
    so the render worker can tell in advance which branch will be asked for); a
    practice or catch step's move is fixed by its role (`known_answers.feedback_plan`)."""
    cfg = study_config(session.study)
    known = feedback_plan(cfg, session.seed, _grid(session)[0], index, state)[1]
    if known is not None:
        return known
    return policy.sample(state, np.random.default_rng([session.seed, 11, index]))


def _policy(mv: ModelVersion) -> SoftmaxPolicy:
    """π_abstract as COACH version `mv` holds it."""
    return SoftmaxPolicy.from_dict(CoachParams.model_validate(mv.params).policy)


def _coach_step(
    session: StudySession, parent: ModelVersion, q: Query, feedback: int
) -> tuple[SoftmaxPolicy, np.ndarray]:
    """COACH for `feedback` on feedback query `q`, from version `parent`: (policy, trace).

    The trace is flat over the policy's parameters (θ, then w for a feature policy)."""
    cc = _coach_cfg(session)
    params = CoachParams.model_validate(parent.params)
    policy = SoftmaxPolicy.from_dict(params.policy)
    step = FeedbackPayload.model_validate(q.payload)
    zeros = np.zeros(policy.n_params)
    trace = np.asarray(params.trace, dtype=np.float64).reshape(-1) if params.trace else zeros
    if step.step_index == 0 or trace.size != policy.n_params:
        trace = zeros  # credit never crosses an episode boundary
    if not _learns(session):
        return policy, trace
    return coach_step(policy, trace, step.row.state, step.row.action, feedback, cc)


def likely_moves(
    db: Session, session: StudySession, prev: Query | None, index: int, state: int
) -> list[int]:
    """The moves `_plan` can pick for feedback query `index` (at `state`), likeliest first.

    Exactly the planned move when the answer to `prev` is applied or stored; else the
    move under each feedback the answer can carry (+1, 0, -1): at most three distinct
    moves, often one or two, never the fourth. The move of the feedback that `prev`'s
    visible outcome suggests comes first (a step into an unwiped cell is mostly
    encouraged, a bump or a revisit discouraged), then those of the other values: a
    participant who judges what they see needs the first branch rendered, even when
    fast participants leave time for only one. The render worker renders speculative
    branches in this order and no others."""
    mv = latest_version(db, session.id, ModelKind.COACH)
    if mv is None:
        return [0, 1, 2, 3]
    policy = _policy(mv)
    answer = (
        db.scalar(select(Answer).where(Answer.query_id == prev.id)) if prev is not None else None
    )
    applied = answer is not None and mv.answer_id == answer.id
    if prev is None or applied or not _feeds(session, prev):
        return [int(planned_move(session, policy, index, state))]
    if answer is not None and answer.feedback is not None:
        known = _coach_step(session, mv, prev, answer.feedback)[0]
        return [int(planned_move(session, known, index, state))]
    moves: list[int] = []
    for f in _feedback_guesses(prev):
        pol = policy if f == 0 else _coach_step(session, mv, prev, f)[0]
        m = int(planned_move(session, pol, index, state))
        if m not in moves:
            moves.append(m)
    return moves


def _feeds(session: StudySession, q: Query) -> bool:
    """Whether the answer to `q` updates π_abstract: a learn step of a session not
    screened out (the others' answers are kept, never learnt from)."""
    return q.role == QueryRole.LEARN and session.status != SessionStatus.SCREENED_OUT


def _feedback_guesses(prev: Query) -> tuple[int, int, int]:
    """The feedback values in the order a teacher is likely to give them for `prev`."""
    step = FeedbackTruth.model_validate(prev.truth or {}).step
    if step is not None and (step.wall_bump or step.revisit):
        return (-1, 0, 1)
    if step is not None and step.entered_unwiped:
        return (1, 0, -1)
    return (0, 1, -1)


def next_state_after(session: StudySession, q: Query) -> int:
    """π_abstract's state for the step after feedback query `q`."""
    row = FeedbackPayload.model_validate(q.payload).row
    if row.done:
        spec, steps = _grid(session)
        return GridWorld(spec, (0, 0), steps).reset()
    return row.next_state


def coach_job(db: Session, job: Job, settings: Settings) -> None:
    """Apply a coach job: a session's first version (and step), or one feedback answer."""
    session = db.get(StudySession, job.session_id)
    assert session is not None
    payload = update_job(job.payload)
    if isinstance(payload, AnswerJob):
        _apply_feedback(db, session, payload.answer_id)
    else:
        _first_version(db, session)


def _first_version(db: Session, session: StudySession) -> None:
    """Version 0 (a uniform policy) and the session's first step, planned with it."""
    if latest_version(db, session.id, ModelKind.COACH) is not None:
        return
    spec, steps = _grid(session)
    n_states = GridWorld(spec, (0, 0), steps).n_states
    policy = _coach_cfg(session).policy(n_states, spec.rows, spec.cols)
    params = CoachParams(policy=policy.to_dict())
    mv = new_version(db, session, ModelKind.COACH, None, None, params=params.dump())
    _plan(db, session, mv, 0, GridWorld(spec, (0, 0), steps).reset())


def _apply_feedback(db: Session, session: StudySession, answer_id: str) -> None:
    """COACH for one answer: the next version, the session's coverage, the next step."""
    answer = db.get(Answer, answer_id)
    assert answer is not None
    if db.scalar(select(ModelVersion.id).where(ModelVersion.answer_id == answer.id)):
        return  # applied already (a re-delivered job): exactly once
    q = db.get(Query, answer.query_id)
    assert q is not None and answer.feedback is not None
    parent = latest_version(db, session.id, ModelKind.COACH)
    assert parent is not None
    step = FeedbackPayload.model_validate(q.payload)
    if not _feeds(session, q):
        # Kept, never learnt from: no version; the step still happened on the desk.
        if answer.applied_at is None:
            answer.applied_at = utcnow()
            _record_coverage(session, step.row)
            _plan(db, session, parent, step.index + 1, next_state_after(session, q))
        return
    policy, trace = _coach_step(session, parent, q, answer.feedback)
    params = CoachParams(policy=policy.to_dict())
    if _coach_cfg(session).trace_decay > 0:
        params.trace = trace.tolist()
    mv = new_version(db, session, ModelKind.COACH, parent, answer, params=params.dump())
    _record_coverage(session, step.row)
    _plan(db, session, mv, step.index + 1, next_state_after(session, q))


def _record_coverage(session: StudySession, row: StepRow) -> None:
    """The session's coverage after step `row`: the episode's so far, or, when the step
    ended its episode, one more finished episode."""
    st = SessionState.model_validate(session.state or {})
    st.current_coverage = row.after.coverage
    if row.done:
        st.coverage_by_episode = [*st.coverage_by_episode, row.after.coverage]
        st.episode = st.episode + 1
        st.current_coverage = None
    session.state = st.dump()
