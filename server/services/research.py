"""Researcher views: sessions with live metrics, ground truth for simulators.

Exports live in `server.services.exports`, the session replay in `server.services.replay`.
"""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session, object_session

from server.models import Answer, Query, Study, StudySession
from server.payloads import FeedbackTruth, PreferenceTruth, SessionState
from server.schemas import (
    ClipTruth,
    QueryTruthPublic,
    SessionMetrics,
    SessionPublic,
    SIPoint,
    StepTruth,
)
from server.services.studies import study_config
from server.statuses import QueryKind, SessionStatus


def session_public(s: StudySession) -> SessionPublic:
    st = SessionState.model_validate(s.state or {})
    db = object_session(s)
    applied = (
        0
        if db is None
        else db.scalar(
            select(func.count()).where(Answer.session_id == s.id, Answer.applied_at.is_not(None))
        )
        or 0
    )
    return SessionPublic(
        applied=applied,
        id=s.id,
        study_id=s.study_id,
        status=SessionStatus(s.status),
        answered=s.answered,
        budget=study_config(s.study).budget,
        controller=s.controller,
        true_phi=s.true_phi,
        created_at=s.created_at,
        completed_at=s.completed_at,
        metrics=SessionMetrics(
            coverage_by_episode=st.coverage_by_episode,
            current_episode_coverage=st.current_coverage,
            si=[SIPoint(step=p.step, estimate=p.estimate, error=p.error) for p in st.si],
        ),
    )


def sessions_of(db: Session, study: Study) -> list[SessionPublic]:
    rows = db.scalars(
        select(StudySession).where(StudySession.held_in(study.id)).order_by(StudySession.created_at)
    ).all()
    return [session_public(s) for s in rows]


def query_truth(db: Session, s: StudySession, q: Query) -> QueryTruthPublic:
    out = QueryTruthPublic(
        query_id=q.id,
        session_id=s.id,
        kind=QueryKind(q.kind),
        true_phi=s.true_phi,
    )
    if q.kind == QueryKind.FEEDBACK:
        step = FeedbackTruth.model_validate(q.truth).step
        if step is not None:
            out.step = StepTruth(
                entered_unwiped=step.entered_unwiped,
                revisit=step.revisit,
                wall_bump=step.wall_bump,
                step_index=step.step_index,
            )
        return out
    for clip, info in zip(
        q.clips, PreferenceTruth.model_validate(q.truth).clips or [], strict=False
    ):
        out.clips.append(
            ClipTruth(
                clip_id=clip.id,
                position=clip.position,
                candidate_index=info.candidate_index,
                candidate=info.candidate,
                outcome=info.outcome,
            )
        )
    return out
