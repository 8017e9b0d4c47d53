"""Participant side: join a study, get the next query, answer it, see progress.

Handlers only read and write the store: joining enqueues the init jobs, answering
enqueues the update job in the same transaction that stores the answer.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import and_, insert, or_, select, update
from sqlalchemy.orm import Session, lazyload

from server.models import (
    Answer,
    Clip,
    ModelVersion,
    Participant,
    Query,
    Study,
    StudySession,
    utcnow,
)
from server.payloads import AnswerJob, FeedbackPayload, SessionState
from server.schemas import (
    PREFERENCE_KINDS,
    AnswerCreate,
    AnswerPublic,
    ClipPublic,
    FeedbackView,
    GridCellsView,
    JoinPublic,
    JoinRequest,
    NextQueryPublic,
    PreferenceView,
    ProgressPublic,
    QueryPublic,
    StudyConfig,
)
from server.security import hash_token, new_id, new_token
from server.services import crowd, jobs, join_keys, limits, pool, reliability
from server.services.clip_access import manifest_url
from server.services.job_keys import JobKey
from server.services.known_answers import data_answered, practice_view, session_length
from server.services.studies import session_config, study_config
from server.services.texts import question, study_texts
from server.statuses import (
    AnswerKind,
    ClipFormat,
    JobOp,
    NextStatus,
    QueryKind,
    QueryRole,
    QueryStatus,
    SessionStatus,
    update_worker,
)


class AnswerRejected(Exception):
    """An answer the store refuses; `status` is the HTTP status to report."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


def join(db: Session, study: Study, body: JoinRequest) -> JoinPublic:
    """A new session of `study`; with a `join_key` already used in this study, the session
    that join made, with the same token (`join_keys.find`; JoinKeyClash when it named
    another external_id). Two racing joins with one key: the unique index refuses the
    second (IntegrityError, 409), whose retry then finds the first."""
    cfg = study_config(study)
    if body.join_key is not None:
        found = join_keys.find(db, study.id, body.join_key, body.external_id)
        if found is not None:
            again, token = found
            return _join_public(study, cfg, again.id, token)
    resumed = crowd.admit(db, study, cfg, body)  # a crowd participant's active session
    if resumed is not None:
        out = _join_public(study, cfg, resumed.session.id, resumed.token)
        return out.model_copy(update={"resumed": True})
    limits.check_capacity(db, study, cfg)
    # A pooled session (first queries prepared) if the study keeps any, else a new one.
    session = pool.claim(db, study) or pool.new_session(db, study, cfg)
    participant = db.get(Participant, session.participant_id)
    assert participant is not None
    participant.external_id = body.external_id
    for name, value in crowd.participant_fields(study, cfg, body.recruitment).items():
        setattr(participant, name, value)
    token = new_token()
    session.token_hash = hash_token(token)
    if body.join_key is not None:
        session.join_key_hash = join_keys.key_hash(study.id, body.join_key)
        session.join_token_sealed = join_keys.seal(study.id, body.join_key, token)
    db.flush()
    pool.top_up(db, study, cfg, delay_s=pool.REFILL_DELAY_S)
    return _join_public(study, cfg, session.id, token)


def _join_public(study: Study, cfg: StudyConfig, session_id: str, token: str) -> JoinPublic:
    return JoinPublic(
        session_id=session_id,
        token=token,
        study_id=study.id,
        task=cfg.task,
        mode=cfg.mode,
        budget=cfg.budget,
        texts=study_texts(cfg),
    )


def progress(session: StudySession) -> ProgressPublic:
    cfg = session_config(session)
    st = SessionState.model_validate(session.state or {})
    end = crowd.ending(session, cfg)
    return ProgressPublic(
        session_id=session.id,
        study_id=session.study_id,
        status=SessionStatus(session.status),
        answered=data_answered(cfg, session.answered),
        budget=cfg.budget,
        completion_code=end.completion_code,
        episode=st.episode,
        coverage_by_episode=st.coverage_by_episode,
        completion_url=end.completion_url,
        questionnaire_pending=end.questionnaire_pending,
    )


def clip_url(sha256: str) -> str:
    return f"/api/v1/clips/{sha256}.mp4"


PARTICIPANT_CLIPS = "/api/v1/session/clips"
"""Where a participant reads its own session's clips (server/routes/clips.py)."""


def clip_public(c: Clip, task: str, clip_base: str) -> ClipPublic:
    """A clip as a page sees it: an MP4's URL, or a state clip's, its scene's and the URL
    of its MP4 (made on demand) under `clip_base`, the reader's route."""
    state = c.format == ClipFormat.STATE
    return ClipPublic(
        id=c.id,
        position=c.position,
        url=f"{clip_base}/{c.id}.mp4" if state else clip_url(c.sha256),
        format="state" if state else "mp4",
        state_url=f"{clip_base}/{c.id}.state" if state else None,
        manifest_url=manifest_url(task) if state else None,
        frames=c.frames,
        fps=c.fps,
        width=c.width,
        height=c.height,
        duration_s=c.frames / c.fps,
    )


def query_public(db: Session, q: Query, clip_base: str = PARTICIPANT_CLIPS) -> QueryPublic:
    mv = db.get(ModelVersion, q.model_version_id) if q.model_version_id else None
    session = db.get(StudySession, q.session_id)
    assert session is not None
    task = session.study.task
    clips = [clip_public(c, task, clip_base) for c in q.clips]
    out = QueryPublic(
        id=q.id,
        seq=q.seq,
        kind=QueryKind(q.kind),
        clips=clips,
        model_version=mv.number if mv else None,
        question=question(session_config(session), q.kind),
    )
    if q.kind == QueryKind.FEEDBACK:
        out.feedback = _feedback_view(FeedbackPayload.model_validate(q.payload))
    else:
        out.preference = PreferenceView(n=len(clips), allowed=list(PREFERENCE_KINDS))
    if q.role == QueryRole.PRACTICE:
        out.role = "practice"
        out.practice = practice_view(q, session)
    return out


def _feedback_view(p: FeedbackPayload) -> FeedbackView:
    row = p.row
    return FeedbackView(
        rows=p.rows,
        cols=p.cols,
        episode=p.episode,
        step_index=p.step_index,
        move=row.move_name,
        goal_cell=row.goal_cell,
        before=GridCellsView(cell=row.before.cell, wiped=row.before.wiped),
        after=GridCellsView(cell=row.after.cell, wiped=row.after.wiped),
    )


def next_query(db: Session, session: StudySession, retry_after_s: float) -> NextQueryPublic:
    prog = progress(session)
    if session.status in (SessionStatus.COMPLETE, SessionStatus.SCREENED_OUT):
        return NextQueryPublic(status=NextStatus.COMPLETE, progress=prog)
    q = db.scalar(
        select(Query)
        .where(
            Query.session_id == session.id,
            Query.status.in_((QueryStatus.READY, QueryStatus.RENDERING)),
        )
        .order_by(Query.seq)
        .limit(1)
    )
    expected_seq = session.answered  # queries are answered strictly in seq order
    if q is None or q.status != QueryStatus.READY or q.seq != expected_seq:
        return NextQueryPublic(
            status=NextStatus.RENDERING, retry_after_s=retry_after_s, progress=prog
        )
    if q.served_at is None:
        q.served_at = utcnow()
    return NextQueryPublic(status=NextStatus.READY, query=query_public(db, q), progress=prog)


@dataclass
class _Parsed:
    kind: AnswerKind
    feedback: int | None
    choice: int | None
    clip_id: str | None


def _parse(q: Query, body: AnswerCreate) -> _Parsed:
    if q.kind == QueryKind.FEEDBACK:
        if body.feedback is None:
            raise AnswerRejected(
                422,
                f"query {q.id} is a feedback step: give 'feedback' in "
                "{-1, 0, 1}, not a preference",
            )
        return _Parsed(AnswerKind.FEEDBACK, body.feedback, None, None)
    if body.preference is None:
        raise AnswerRejected(
            422, f"query {q.id} is a preference: give 'preference', not 'feedback'"
        )
    pref = body.preference
    if pref.kind != AnswerKind.CHOICE:
        return _Parsed(AnswerKind(pref.kind), None, None, None)
    ids = [c.id for c in q.clips]
    if pref.clip_id not in ids:
        raise AnswerRejected(
            422, f"clip {pref.clip_id!r} is not in query {q.id} (its clips: {', '.join(ids)})"
        )
    return _Parsed(AnswerKind.CHOICE, None, ids.index(pref.clip_id), pref.clip_id)


def _answer_public(
    a: Answer, session: StudySession, replayed: bool, version_before: int | None
) -> AnswerPublic:
    return AnswerPublic(
        answer_id=a.client_id,
        query_id=a.query_id,
        session_id=a.session_id,
        kind=AnswerKind(a.kind),
        feedback=a.feedback,
        choice=a.choice,
        clip_id=a.clip_id,
        received_at=a.received_at,
        model_version_before=version_before,
        replayed=replayed,
        progress=progress(session),
    )


CLIENT_CLOCK_SKEW = timedelta(minutes=10)
"""How far a client's clock may be off: its shown_at/answered_at must lie between the
query's creation and now, each widened by this much."""


def check_client_times(q: Query, body: AnswerCreate, now: datetime) -> None:
    """Refuse client times (already in UTC, schemas.ClientTime) that cannot be this
    query's: before it was created or after now, give or take CLIENT_CLOCK_SKEW."""
    lo, hi = q.created_at - CLIENT_CLOCK_SKEW, now + CLIENT_CLOCK_SKEW
    for name, t in (("shown_at", body.shown_at), ("answered_at", body.answered_at)):
        if t is not None and not lo <= t <= hi:
            raise AnswerRejected(
                422,
                f"{name} {t.isoformat()} is outside this query's time window "
                f"({lo.isoformat()} to {hi.isoformat()}: from its creation to now, give or "
                f"take {CLIENT_CLOCK_SKEW.seconds // 60} min); check the device clock",
            )
    if body.shown_at and body.answered_at and body.answered_at < body.shown_at:
        raise AnswerRejected(422, "answered_at is before shown_at")


def answer(db: Session, session: StudySession, body: AnswerCreate) -> AnswerPublic:
    """Store an answer and enqueue its update, or raise AnswerRejected (nothing written).

    `session` must have been read, row-locked, in this transaction
    (`participant_session(..., for_update=True)`), so the check-then-insert below cannot
    race a retry. The answer path is the hottest write of a study, so it issues two
    reads (the query with its model version's number; any answer already on this query
    or with this id) and plain INSERT/UPDATE statements.
    """
    row = db.execute(
        select(Query, ModelVersion.number)
        .outerjoin(ModelVersion, ModelVersion.id == Query.model_version_id)
        .where(Query.id == body.query_id)
        .options(lazyload(Query.clips))  # only a preference's check reads them
    ).first()
    if row is None:
        raise AnswerRejected(404, f"query {body.query_id!r} does not exist")
    q, number = row
    version_before: int | None = number
    if q.session_id != session.id:
        raise AnswerRejected(403, f"query {q.id} belongs to another session, not to yours")
    parsed = _parse(q, body)
    # Answer ids are scoped to their session: another session's answer with this id is
    # no clash (nor a way to learn which ids others used); it only means the row key
    # (Answer.id) cannot be the client's id, so the row gets a fresh one.
    clashes = db.scalars(
        select(Answer).where(
            or_(
                Answer.query_id == q.id,
                and_(Answer.session_id == session.id, Answer.client_id == body.answer_id),
                Answer.id == body.answer_id,
            )
        )
    ).all()
    existing = next((x for x in clashes if x.query_id == q.id), None)
    same_id = next(
        (x for x in clashes if x.session_id == session.id and x.client_id == body.answer_id),
        None,
    )
    if existing is not None:
        if existing.client_id == body.answer_id and (
            (existing.kind, existing.feedback, existing.choice)
            == (parsed.kind, parsed.feedback, parsed.choice)
        ):
            if existing.model_version_before_id != q.model_version_id:
                mv = db.get(ModelVersion, existing.model_version_before_id)
                version_before = mv.number if mv else None
            return _answer_public(existing, session, True, version_before)
        raise AnswerRejected(
            409,
            f"query {q.id} was already answered (answer {existing.client_id}); a query takes one "
            "answer",
        )
    if same_id is not None:
        raise AnswerRejected(
            409,
            f"answer id {body.answer_id!r} was already used for query {same_id.query_id}; "
            "send a fresh id",
        )
    if q.status != QueryStatus.READY or q.served_at is None:
        raise AnswerRejected(409, f"query {q.id} is not open for answers (status {q.status})")
    now = utcnow()
    check_client_times(q, body, now)
    key_taken = any(x.id == body.answer_id for x in clashes)
    row_id = new_id() if key_taken else body.answer_id
    fields: dict[str, Any] = {
        "id": row_id,
        "client_id": body.answer_id,
        "query_id": q.id,
        "session_id": session.id,
        "kind": parsed.kind,
        "feedback": parsed.feedback,
        "choice": parsed.choice,
        "clip_id": parsed.clip_id,
        "shown_at": body.shown_at or q.served_at,
        "answered_at": body.answered_at,
        "playback_position_s": body.playback_position_s,
        "received_at": now,
        "model_version_before_id": q.model_version_id,
    }
    # Plain INSERT/UPDATE statements, not unit-of-work objects: the same rows for a
    # fraction of the ORM's bookkeeping (synchronize_session keeps `q` and `session`
    # in step). The checks above ran in this transaction, which holds the session's row.
    db.execute(insert(Answer).values(**fields))
    db.execute(update(Query).where(Query.id == q.id).values(status=QueryStatus.ANSWERED))
    done: dict[str, Any] = {}
    active = session.status == SessionStatus.ACTIVE
    # The study's exclusion rules, applied live: a failed catch can screen the session out.
    if q.role == QueryRole.CATCH and active and reliability.screen(db, session) is not None:
        done = {"status": SessionStatus.SCREENED_OUT, "completed_at": now}
    if not done and active and session.answered + 1 >= session_length(session_config(session)):
        done = {
            "status": SessionStatus.COMPLETE,
            "completed_at": now,
            "completion_code": secrets.token_hex(4).upper(),
        }
    db.execute(
        update(StudySession)
        .where(StudySession.id == session.id)
        .values(answered=session.answered + 1, **done)
    )
    worker = update_worker(q.kind)
    # The key holds the answer's row key, new by the checks above: no lookup needed (the
    # unique constraint on the key still refuses a duplicate).
    jobs.enqueue_new(
        db,
        worker,
        session.id,
        JobKey.answer(row_id),
        AnswerJob(op=JobOp.ANSWER, answer_id=row_id).dump(),
    )
    a = Answer(**fields)  # not added: the row is written above; this shapes the reply
    return _answer_public(a, session, False, version_before)
