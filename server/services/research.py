"""Researcher views: sessions with live metrics, ground truth, streamed export."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, object_session, sessionmaker

from server.models import Answer, ModelVersion, Query, Study, StudySession
from server.payloads import FeedbackPayload, FeedbackTruth, PreferenceTruth, SessionState, StepRow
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
        select(StudySession)
        .where(StudySession.study_id == study.id)
        .order_by(StudySession.created_at)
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


EXPORT_COLUMNS = (
    "study_id",
    "session_id",
    "answer_id",
    "query_id",
    "query_seq",
    "query_kind",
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


def export_rows(factory: sessionmaker[Session], study_id: str) -> Iterator[dict[str, Any]]:
    """One dict per acknowledged answer, ordered by session and query position.

    Read one session at a time in a short transaction that ends before its rows are
    yielded: no transaction (on SQLite: no writer lock) stays open while the stream
    waits on the network, so answers keep landing during a long export."""
    for sid in _session_ids(factory, study_id):
        with factory() as db:
            rows = list(_session_rows(db, study_id, sid))
            db.rollback()
        yield from rows


def _session_ids(factory: sessionmaker[Session], study_id: str) -> list[str]:
    with factory() as db:
        ids = list(
            db.scalars(
                select(StudySession.id)
                .where(StudySession.study_id == study_id)
                .order_by(StudySession.created_at)
            )
        )
        db.rollback()
    return ids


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


def export_jsonl(factory: sessionmaker[Session], study_id: str) -> Iterator[bytes]:
    for row in export_rows(factory, study_id):
        yield (json.dumps(row) + "\n").encode()


FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
"""What makes a spreadsheet read a cell as a formula (OWASP, CSV injection)."""


def csv_cell(value: Any) -> Any:
    """One CSV cell: lists and dicts as JSON; a text cell that a spreadsheet would run as
    a formula gets a leading single quote (OWASP's neutralisation). Numbers stay numbers
    (-1 is a feedback value, not a formula)."""
    if isinstance(value, list | dict):
        value = json.dumps(value)
    if isinstance(value, str) and value.startswith(FORMULA_PREFIXES):
        return "'" + value
    return value


def export_csv(factory: sessionmaker[Session], study_id: str) -> Iterator[bytes]:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=EXPORT_COLUMNS)
    writer.writeheader()
    yield buf.getvalue().encode()
    for row in export_rows(factory, study_id):
        buf.seek(0)
        buf.truncate()
        writer.writerow({k: csv_cell(v) for k, v in row.items()})
        yield buf.getvalue().encode()
