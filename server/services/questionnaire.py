"""The post-session questionnaire: the study's Likert and free-text items, answered once
after the last query and before the completion code (or redirect).

Stored as one `QuestionnaireAnswer` row per item of the study's questionnaire, all
written in one transaction (a skipped optional item is a row with both values null), so
"answered" is "has rows" and a retry with the same answers is recognised and replayed.
"""

from __future__ import annotations

import unicodedata

from sqlalchemy import insert, select
from sqlalchemy.orm import Session, object_session

from server.models import QuestionnaireAnswer, StudySession, utcnow
from server.schemas import (
    LikertItem,
    QuestionnaireAnswers,
    QuestionnairePublic,
    QuestionnaireValue,
    StudyConfig,
    TextItem,
)
from server.statuses import SessionStatus

TEXT_CONTROLS = frozenset("\n\t")
"""The control characters free text may hold (line breaks and tabs, nothing else)."""


class QuestionnaireRejected(Exception):
    """Answers the store refuses: `status` is the HTTP status, `reasons` say why."""

    def __init__(self, status: int, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.status = status
        self.reasons = reasons


def stored(db: Session, session_id: str) -> dict[str, QuestionnaireValue] | None:
    """The session's answers by item id (None: not answered yet)."""
    rows = db.scalars(
        select(QuestionnaireAnswer).where(QuestionnaireAnswer.session_id == session_id)
    ).all()
    if not rows:
        return None
    return {r.item_id: r.rating if r.kind == "likert" else r.text for r in rows}


def pending(session: StudySession, cfg: StudyConfig) -> bool:
    """Whether `session` has finished its queries but not yet its questionnaire."""
    if session.status != SessionStatus.COMPLETE or not cfg.questionnaire:
        return False
    db = object_session(session)
    assert db is not None, "pending() needs a session attached to the store"
    found = db.scalar(
        select(QuestionnaireAnswer.id).where(QuestionnaireAnswer.session_id == session.id).limit(1)
    )
    return found is None


def public(db: Session, session: StudySession, cfg: StudyConfig) -> QuestionnairePublic:
    answers = stored(db, session.id)
    return QuestionnairePublic(
        items=list(cfg.questionnaire), answered=answers is not None, answers=answers
    )


def _text_problem(item: TextItem, value: str) -> str | None:
    if len(value) > item.max_length:
        return f"{item.id}: at most {item.max_length} characters, got {len(value)}"
    for i, ch in enumerate(value):
        if unicodedata.category(ch) in ("Cc", "Cs") and ch not in TEXT_CONTROLS:
            return f"{item.id}: must not contain control characters (U+{ord(ch):04X} at {i})"
    return None


def _check(item: LikertItem | TextItem, value: QuestionnaireValue) -> str | None:
    if isinstance(item, LikertItem):
        if not isinstance(value, int) or not 1 <= value <= item.scale:
            return f"{item.id}: a rating must be a whole number from 1 to {item.scale}"
        return None
    if not isinstance(value, str):
        return f"{item.id}: give text"
    return _text_problem(item, value)


def _normalised(cfg: StudyConfig, body: QuestionnaireAnswers) -> dict[str, QuestionnaireValue]:
    """Every item's answer (None where skipped), or QuestionnaireRejected(422) with every
    reason found."""
    items = {item.id: item for item in cfg.questionnaire}
    reasons = [
        f"{name}: not an item of this questionnaire (its items: {', '.join(items)})"
        for name in body.answers
        if name not in items
    ]
    out: dict[str, QuestionnaireValue] = {}
    for item_id, item in items.items():
        value = body.answers.get(item_id)
        if isinstance(value, str) and not value.strip():
            value = None  # blank text is a skipped item
        if value is None:
            if item.required:
                reasons.append(f"{item_id}: this item needs an answer")
            out[item_id] = None
            continue
        problem = _check(item, value)
        if problem is not None:
            reasons.append(problem)
        out[item_id] = value
    if reasons:
        raise QuestionnaireRejected(422, reasons)
    return out


def submit(
    db: Session, session: StudySession, cfg: StudyConfig, body: QuestionnaireAnswers
) -> tuple[dict[str, QuestionnaireValue], bool]:
    """Store the answers (and return them, False), or return the stored ones (True) for a
    retry with the same answers; QuestionnaireRejected otherwise. `session` must be
    row-locked in this transaction (`participant_session(..., for_update=True)`)."""
    if not cfg.questionnaire:
        raise QuestionnaireRejected(404, ["this study has no questionnaire"])
    if session.status != SessionStatus.COMPLETE:
        why = (
            "this session was screened out; it has no questionnaire"
            if session.status == SessionStatus.SCREENED_OUT
            else "the questionnaire opens after the last query"
        )
        raise QuestionnaireRejected(409, [why])
    answers = _normalised(cfg, body)
    before = stored(db, session.id)
    if before is not None:
        if before == answers:
            return before, True
        raise QuestionnaireRejected(
            409, ["the questionnaire was already answered (it takes one set of answers)"]
        )
    now = utcnow()
    kinds = {item.id: item.kind for item in cfg.questionnaire}
    db.execute(
        insert(QuestionnaireAnswer),
        [
            {
                "session_id": session.id,
                "item_id": item_id,
                "kind": kinds[item_id],
                "rating": value if isinstance(value, int) else None,
                "text": value if isinstance(value, str) else None,
                "received_at": now,
            }
            for item_id, value in answers.items()
        ],
    )
    return answers, False
