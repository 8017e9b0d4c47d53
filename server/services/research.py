"""Researcher views: sessions with live metrics, ground truth for simulators.

Exports live in `server.services.exports`, the session replay in `server.services.replay`.
"""

from __future__ import annotations

from pydantic import BaseModel, Field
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
from server.statuses import CONTROLLER_PENDING, QueryKind, QueryRole, SessionStatus


class AnswerCounts(BaseModel):
    """A session's answers in the study's own terms."""

    data: int = Field(
        description="answers that count toward the budget (catch and repeat "
        "queries included: they are part of it)"
    )
    practice: int = Field(description="answers to the tutorial's practice queries (not data)")
    catch: int = Field(description="answers to catch queries (known answer, quality control)")
    repeat: int = Field(description="answers to repeated queries (test-retest)")


class SessionRowPublic(SessionPublic):
    """A session as the dashboard lists it: `SessionPublic` with its answers counted by
    role and its controller in words."""

    counts: AnswerCounts
    controller_text: str = Field(description="the controller, for people to read")


class SessionRowsPublic(BaseModel):
    data: list[SessionRowPublic]
    count: int


def controller_text(label: str, task: str) -> str:
    """The controller label a render worker stored (`core.policy.learned.load_or_expert`:
    "pi_actual", or "expert (pi_actual unavailable: <error>)") in a researcher's words:
    what runs the arm and, when the trained policy is missing, how to make it."""
    if label == "pi_actual":
        return "trained policy (π_actual)"
    if label == CONTROLLER_PENDING:
        return "not chosen yet (first clip not rendered)"
    if label.startswith("expert ("):
        return f"expert controller (no trained policy: run `coachlab pretrain --task {task}`)"
    if label == "expert":
        return "expert controller"
    return label


def answer_counts(db: Session | None, s: StudySession) -> AnswerCounts:
    by_role: dict[str, int] = {}
    if db is not None:
        rows = db.execute(
            select(Query.role, func.count())
            .join(Answer, Answer.query_id == Query.id)
            .where(Answer.session_id == s.id)
            .group_by(Query.role)
        ).all()
        by_role = {str(role): int(n) for role, n in rows}
    practice = by_role.get(QueryRole.PRACTICE, 0)
    return AnswerCounts(
        data=sum(by_role.values()) - practice,
        practice=practice,
        catch=by_role.get(QueryRole.CATCH, 0),
        repeat=by_role.get(QueryRole.REPEAT, 0),
    )


def session_row(s: StudySession) -> SessionRowPublic:
    db = object_session(s)
    return SessionRowPublic(
        **session_public(s).model_dump(),
        counts=answer_counts(db, s),
        controller_text=controller_text(s.controller, study_config(s.study).task),
    )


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


def sessions_of(db: Session, study: Study) -> list[SessionRowPublic]:
    rows = db.scalars(
        select(StudySession).where(StudySession.held_in(study.id)).order_by(StudySession.created_at)
    ).all()
    return [session_row(s) for s in rows]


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
