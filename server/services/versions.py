"""A session's model versions: each update appends one to its kind's chain, naming its answer."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Answer, ModelVersion, StudySession, utcnow
from server.statuses import ModelKind


def latest_version(db: Session, session_id: str, kind: ModelKind) -> ModelVersion | None:
    return db.scalar(
        select(ModelVersion)
        .where(ModelVersion.session_id == session_id, ModelVersion.kind == kind)
        .order_by(ModelVersion.number.desc())
        .limit(1)
    )


def new_version(
    db: Session,
    session: StudySession,
    kind: ModelKind,
    parent: ModelVersion | None,
    answer: Answer | None,
    **fields: Any,
) -> ModelVersion:
    mv = ModelVersion(
        session_id=session.id,
        kind=kind,
        number=0 if parent is None else parent.number + 1,
        parent_id=None if parent is None else parent.id,
        answer_id=None if answer is None else answer.id,
        **fields,
    )
    db.add(mv)
    db.flush()
    if answer is not None:
        answer.applied_at = utcnow()
    return mv
