"""One dict per acknowledged answer: the rows JSON Lines and CSV exports share."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Answer, ModelVersion, Query, StudySession
from server.payloads import FeedbackPayload, PreferenceTruth, StepRow
from server.statuses import QueryKind

EXPORT_COLUMNS = (
    "study_id",
    "session_id",
    "answer_id",
    "query_id",
    "query_seq",
    "query_kind",
    "query_role",
    "answer_kind",
    "feedback",
    "choice",
    "clip_id",
    "clips",
    "candidates",
    "move",
    "grid_state",
    "planned_with_version",
    "model_version_before",
    "model_version_after",
    "model_version_after_id",
    "estimate_after",
    "true_phi",
    "query_ready_at",
    "shown_at",
    "answered_at",
    "received_at",
    "applied_at",
    "render_s",
    "playback_position_s",
)


def _iso(t: datetime | None) -> str | None:
    return t.isoformat() if t is not None else None


def session_ids(factory: sessionmaker[Session], study_id: str) -> list[str]:
    """The study's sessions, oldest first, read in a transaction of their own. Pooled
    sessions (made ahead of a join, no participant yet) are no one's data."""
    with factory() as db:
        ids = list(
            db.scalars(
                select(StudySession.id)
                .where(StudySession.held_in(study_id))
                .order_by(StudySession.created_at, StudySession.id)
            )
        )
        db.rollback()
    return ids


def export_rows(factory: sessionmaker[Session], study_id: str) -> Iterator[dict[str, Any]]:
    """One dict per acknowledged answer, ordered by session and query position.

    Read one session at a time in a short transaction that ends before its rows are
    yielded: no transaction (on SQLite: no writer lock) stays open while the stream
    waits on the network, so answers keep landing during a long export."""
    for sid in session_ids(factory, study_id):
        with factory() as db:
            rows = list(_session_rows(db, study_id, sid))
            db.rollback()
        yield from rows


def _session_rows(db: Session, study_id: str, sid: str) -> Iterator[dict[str, Any]]:
    s = db.get(StudySession, sid)
    assert s is not None
    answers = db.execute(
        select(Answer, Query)
        .join(Query, Query.id == Answer.query_id)
        .where(Answer.session_id == sid)
        .order_by(Query.seq)
    ).all()
    versions = {
        mv.id: mv for mv in db.scalars(select(ModelVersion).where(ModelVersion.session_id == sid))
    }
    after_by_answer = {mv.answer_id: mv for mv in versions.values() if mv.answer_id}
    for a, q in answers:
        before = versions.get(a.model_version_before_id or -1)
        after = after_by_answer.get(a.id)
        row = _step_row(q)
        yield {
            "study_id": study_id,
            "session_id": sid,
            "answer_id": a.client_id,
            "query_id": q.id,
            "query_seq": q.seq,
            "query_kind": q.kind,
            "query_role": q.role,
            "answer_kind": a.kind,
            "feedback": a.feedback,
            "choice": a.choice,
            "clip_id": a.clip_id,
            "clips": [{"id": c.id, "sha256": c.sha256, "position": c.position} for c in q.clips],
            "candidates": _candidates(q),
            "move": row.move_name if row else None,
            "grid_state": row.state if row else None,
            "planned_with_version": q.model_version_id,
            "model_version_before": before.number if before else None,
            "model_version_after": after.number if after else None,
            "model_version_after_id": after.id if after else None,
            "estimate_after": after.estimate if after else None,
            "true_phi": s.true_phi,
            "query_ready_at": _iso(q.ready_at),
            "shown_at": _iso(a.shown_at),
            "answered_at": _iso(a.answered_at),
            "received_at": _iso(a.received_at),
            "applied_at": _iso(a.applied_at),
            "render_s": q.render_s,
            "playback_position_s": a.playback_position_s,
        }


def _step_row(q: Query) -> StepRow | None:
    if q.kind != QueryKind.FEEDBACK:
        return None
    return FeedbackPayload.model_validate(q.payload).row


def _candidates(q: Query) -> list[float] | None:
    """The Φ values a preference query's clips showed, in position order."""
    if q.kind != QueryKind.PREFERENCE:
        return None
    return [c.candidate for c in PreferenceTruth.model_validate(q.truth).clips or []] or None
