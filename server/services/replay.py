"""A session's replay: every query its participant was shown, with the clips as they got
them, the answer and its response time, and the model after the update it made."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Answer, ModelVersion, Query, StudySession
from server.payloads import FeedbackPayload, PreferenceTruth
from server.schemas import (
    SessionTimelinePublic,
    TimelineAfter,
    TimelineAnswer,
    TimelineEntry,
)
from server.services.participation import query_public
from server.services.studies import study_config
from server.statuses import SHOWN, AnswerKind, QueryKind, SessionStatus


def _answer(a: Answer) -> TimelineAnswer:
    response = (
        (a.answered_at - a.shown_at).total_seconds()
        if a.answered_at is not None and a.shown_at is not None
        else None
    )
    return TimelineAnswer(
        kind=AnswerKind(a.kind),
        feedback=a.feedback,
        choice=a.choice,
        clip_id=a.clip_id,
        shown_at=a.shown_at,
        answered_at=a.answered_at,
        response_s=response,
    )


def _after(s: StudySession, q: Query, mv: ModelVersion) -> TimelineAfter:
    coverage = None
    if q.kind == QueryKind.FEEDBACK:
        coverage = FeedbackPayload.model_validate(q.payload).row.after.coverage
    error = None
    if mv.estimate is not None and s.true_phi is not None:
        error = abs(mv.estimate - s.true_phi)
    return TimelineAfter(
        model_version=mv.number, estimate=mv.estimate, abs_error=error, coverage=coverage
    )


def session_timeline(db: Session, s: StudySession) -> SessionTimelinePublic:
    queries = db.scalars(
        select(Query).where(Query.session_id == s.id, Query.status.in_(SHOWN)).order_by(Query.seq)
    ).all()
    answers = {a.query_id: a for a in db.scalars(select(Answer).where(Answer.session_id == s.id))}
    versions = {
        mv.answer_id: mv
        for mv in db.scalars(
            select(ModelVersion).where(
                ModelVersion.session_id == s.id, ModelVersion.answer_id.is_not(None)
            )
        )
    }
    entries = []
    for q in queries:
        a = answers.get(q.id)
        mv = versions.get(a.id) if a is not None else None
        candidates = None
        if q.kind == QueryKind.PREFERENCE:
            truth = PreferenceTruth.model_validate(q.truth).clips or []
            candidates = [c.candidate for c in truth] or None
        entries.append(
            TimelineEntry(
                query_id=q.id,
                seq=q.seq,
                kind=QueryKind(q.kind),
                role=q.role,
                clips=query_public(db, q, f"/api/v1/sessions/{s.id}/clips").clips,
                candidates=candidates,
                answer=_answer(a) if a is not None else None,
                after=_after(s, q, mv) if mv is not None else None,
            )
        )
    return SessionTimelinePublic(
        session_id=s.id,
        study_id=s.study_id,
        task=study_config(s.study).task,
        status=SessionStatus(s.status),
        true_phi=s.true_phi,
        entries=entries,
    )
