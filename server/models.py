"""The store: studies, participants, sessions, queries, clips, answers, model versions, jobs.

Ids are random hex strings (public, unguessable) except for jobs and model
versions, which are ordered integers. Every participant-visible row belongs to
exactly one session; every model version names the answer that produced it.
"""

from __future__ import annotations

import secrets
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    TypeDecorator,
    UniqueConstraint,
    and_,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.sql.elements import ColumnElement

from server.security import new_id
from server.statuses import JobStatus, QueryRole, SessionStatus


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timezone-aware UTC datetime on every backend: SQLite hands back naive values,
    which are UTC here, so a replayed answer reads exactly as the original did."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        # SQLite keeps the wall time and drops the offset: store the UTC instant, so that a
        # 12:00+02:00 reads back as 10:00+00:00, not 12:00+00:00.
        if value is not None and value.tzinfo is not None:
            return value.astimezone(UTC)
        return value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is not None and value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value


class Base(DeclarativeBase):
    type_annotation_map = {  # noqa: RUF012
        dict[str, Any]: JSON,
        list[Any]: JSON,
        datetime: UTCDateTime(),
    }


class Researcher(Base):
    __tablename__ = "researchers"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Study(Base):
    __tablename__ = "studies"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    owner_id: Mapped[str] = mapped_column(ForeignKey("researchers.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    task: Mapped[str] = mapped_column(String(16))
    mode: Mapped[str] = mapped_column(String(16))
    config: Mapped[dict[str, Any]]
    """The validated StudyCreate settings (grid, Φ, N, p, true φ rule, budget, ...)."""
    is_demo: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    id_salt: Mapped[str | None] = mapped_column(String(64), default=lambda: secrets.token_hex(32))
    """The study's own key for hashing crowd-platform ids (HMAC-SHA256,
    `server.services.crowd`), made with the study; never exported or shown."""

    sessions: Mapped[list[StudySession]] = relationship(back_populates="study")


class Participant(Base):
    __tablename__ = "participants"
    __table_args__ = (
        Index("uq_participants_study_platform_id", "study_id", "platform_id_hash", unique=True),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id"), index=True)
    external_id: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # A crowd platform's participant (docs/studies.md): one row per platform id and study.
    platform: Mapped[str | None] = mapped_column(String(16))
    """'prolific' or 'mturk' (null: joined without recruitment parameters)."""
    platform_id_hash: Mapped[str | None] = mapped_column(String(64))
    """HMAC-SHA256 of PROLIFIC_PID / workerId under the study's `id_salt` (hex)."""
    platform_id: Mapped[str | None] = mapped_column(String(100))
    """The id in clear, only where the study's crowd.store_clear_ids asks for it."""
    platform_study_id: Mapped[str | None] = mapped_column(String(100))
    """STUDY_ID / hitId."""
    platform_session_id: Mapped[str | None] = mapped_column(String(100))
    """SESSION_ID / assignmentId: the submission; resuming needs the same one."""
    declined_at: Mapped[datetime | None]
    """When the participant declined consent (their session is screened out)."""


class StudySession(Base):
    """One participant's run through a study, with its hidden ground truth."""

    __tablename__ = "sessions"
    __table_args__ = (
        Index("uq_sessions_study_join_key", "study_id", "join_key_hash", unique=True),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    study_id: Mapped[str] = mapped_column(ForeignKey("studies.id"), index=True)
    participant_id: Mapped[str] = mapped_column(ForeignKey("participants.id"))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    status: Mapped[str] = mapped_column(String(16), default=SessionStatus.ACTIVE)
    """A SessionStatus."""
    seed: Mapped[int] = mapped_column(Integer)
    true_phi: Mapped[float | None] = mapped_column(Float)
    """Hidden from participants; exposed to researchers (and the simulator)."""
    controller: Mapped[str] = mapped_column(String(120))
    """What runs the arm: 'pi_actual' or 'expert (...)'."""
    state: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """Progress bookkeeping (episodes, coverage per episode, SI errors), JSON."""
    probe_slices: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    """npy bytes: the session's fixed slices that SI estimates are read from."""
    answered: Mapped[int] = mapped_column(Integer, default=0)
    completion_code: Mapped[str | None] = mapped_column(String(32))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    completed_at: Mapped[datetime | None]
    join_key_hash: Mapped[str | None] = mapped_column(String(64))
    """Domain-separated SHA-256 of the client's join key (`server.services.join_keys`):
    a retried join with the key finds this session. Unique within the study."""
    join_token_sealed: Mapped[str | None] = mapped_column(String(128))
    """The session's token sealed under the join key (hex), so a retried join can hand
    back the same token while the store keeps neither the token nor the key."""
    pooled: Mapped[bool] = mapped_column(Boolean, default=False, server_default="0")
    """Made ahead of any participant, its first queries prepared (`server.services.pool`);
    a join claims it. Pooled sessions are not shown to researchers or counted."""

    study: Mapped[Study] = relationship(back_populates="sessions")

    @classmethod
    def held_in(cls, study_id: str) -> ColumnElement[bool]:
        """A WHERE clause: `study_id`'s sessions that participants hold, not the pool's
        (those are nobody's yet: never listed, counted, exported or scored)."""
        return and_(cls.study_id == study_id, cls.pooled.is_(False))


class Query(Base):
    """Something shown to a participant: a feedback step or an N-way preference.

    Feedback queries are rendered speculatively (one per possible move, status
    'speculative') before the previous answer arrives; the COACH update picks one,
    which becomes 'ready' with the model version that planned it.
    """

    __tablename__ = "queries"
    __table_args__ = (
        Index("ix_queries_session_seq", "session_id", "seq"),
        UniqueConstraint("session_id", "seq", "branch", name="uq_queries_session_seq_branch"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    """Position in the session (0-based); speculative siblings share it."""
    branch: Mapped[int] = mapped_column(Integer, default=-1)
    """Feedback: the move (0..3) this query executes; preference: -1."""
    kind: Mapped[str] = mapped_column(String(16))
    """A QueryKind."""
    status: Mapped[str] = mapped_column(String(16))
    """A QueryStatus."""
    role: Mapped[str] = mapped_column(String(16), default=QueryRole.LEARN, server_default="learn")
    """A QueryRole: only 'learn' answers feed the models."""
    model_version_id: Mapped[int | None] = mapped_column(Integer, index=True)
    """The model version that planned (feedback) or proposed (preference) this query.
    No FK: queries, answers and model versions refer to each other."""
    payload: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """What the participant sees besides clips (grid view, planned move, N)."""
    truth: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """Hidden: step outcome / clip outcomes that simulated teachers judge."""
    sim_state: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    """Feedback: the simulation snapshot after this step (mj_getState + stack), to resume."""
    slices: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    """Preference: npy bytes of the trajectory slices from this query's rollouts."""
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    ready_at: Mapped[datetime | None]
    served_at: Mapped[datetime | None]
    render_s: Mapped[float | None] = mapped_column(Float)

    clips: Mapped[list[Clip]] = relationship(order_by="Clip.position", lazy="selectin")


class Clip(Base):
    """A rendered MP4 of a query, stored content-addressed under clips_dir/<sha[:2]>/<sha>.mp4."""

    __tablename__ = "clips"
    __table_args__ = (UniqueConstraint("query_id", "position", name="uq_clips_query_position"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    query_id: Mapped[str] = mapped_column(ForeignKey("queries.id"), index=True)
    position: Mapped[int] = mapped_column(Integer)
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    size: Mapped[int] = mapped_column(Integer)
    frames: Mapped[int] = mapped_column(Integer)
    fps: Mapped[float] = mapped_column(Float)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    candidate_index: Mapped[int | None] = mapped_column(Integer)
    """Preference clips: the index into Φ the controller believed (hidden from participants)."""
    cached: Mapped[bool] = mapped_column(Boolean, default=False, server_default="0")
    """Taken from the clip cache (`ClipCacheEntry`) rather than rendered for this query."""
    format: Mapped[str] = mapped_column(String(8), default="mp4", server_default="mp4")
    """A ClipFormat: 'mp4' (a file under clips_dir) or 'state' (poses the page draws,
    whose bytes are the `ClipBlob` of the same sha256)."""
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ClipBlob(Base):
    """A state clip's bytes (core.render.state_clip), content-addressed: small enough
    (~12 KB for 3 s) to live in the store, so every server and worker sees the same
    clips with nothing shared but the database, and a clip replays byte for byte."""

    __tablename__ = "clip_blobs"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Answer(Base):
    """One acknowledged answer. `client_id` is the client's answer id (idempotent retries),
    unique within its session only: two sessions may use the same one without either
    learning of the other. `id`, the row's key (jobs and model versions name it), is the
    client's id when no other session's answer holds it, otherwise a fresh random id."""

    __tablename__ = "answers"
    __table_args__ = (
        Index("ix_answers_session_client_id", "session_id", "client_id", unique=True),
    )

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    client_id: Mapped[str] = mapped_column(String(64))
    query_id: Mapped[str] = mapped_column(ForeignKey("queries.id"), unique=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    """An AnswerKind."""
    feedback: Mapped[int | None] = mapped_column(Integer)
    choice: Mapped[int | None] = mapped_column(Integer)
    """Position of the chosen clip in the query."""
    clip_id: Mapped[str | None] = mapped_column(String(32))
    shown_at: Mapped[datetime | None]
    answered_at: Mapped[datetime | None]
    """Client clock, as reported."""
    playback_position_s: Mapped[float | None] = mapped_column(Float)
    received_at: Mapped[datetime] = mapped_column(default=utcnow)
    model_version_before_id: Mapped[int | None] = mapped_column(Integer)
    """The version the query was planned with (no FK, see Query.model_version_id)."""
    applied_at: Mapped[datetime | None]


class QuestionnaireAnswer(Base):
    """One item of a session's post-session questionnaire (one row per item of the study's
    questionnaire, written together once; a skipped optional item has both values null)."""

    __tablename__ = "questionnaire_answers"
    __table_args__ = (
        UniqueConstraint("session_id", "item_id", name="uq_questionnaire_answers_item"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    item_id: Mapped[str] = mapped_column(String(40))
    kind: Mapped[str] = mapped_column(String(16))
    """'likert' or 'text', as the study's item."""
    rating: Mapped[int | None] = mapped_column(Integer)
    """A likert item's answer, 1..scale."""
    text: Mapped[str | None] = mapped_column(String(5000))
    """A text item's answer."""
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class ModelVersion(Base):
    """π_abstract θ (kind 'coach', JSON) or SI weights (kind 'si', torch bytes) of a session."""

    __tablename__ = "model_versions"
    __table_args__ = (
        UniqueConstraint("session_id", "kind", "number", name="uq_model_versions_number"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    kind: Mapped[str] = mapped_column(String(8))
    """A ModelKind."""
    number: Mapped[int] = mapped_column(Integer)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("model_versions.id"))
    answer_id: Mapped[str | None] = mapped_column(ForeignKey("answers.id"), unique=True)
    """The answer whose update produced this version (None for the initial one)."""
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    """COACH: SoftmaxPolicy.to_dict() (+ trace); SI: estimate, belief."""
    weights: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    """SI: torch.save(SIModel.to_checkpoint()) bytes."""
    estimate: Mapped[float | None] = mapped_column(Float)
    loss: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Job(Base):
    """Work for a worker: render | coach | sysid. Claimed atomically, applied once."""

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_claim", "kind", "status", "id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    kind: Mapped[str] = mapped_column(String(16))
    """A JobKind."""
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"), index=True)
    dedupe_key: Mapped[str] = mapped_column(String(200), unique=True)
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED)
    """A JobStatus."""
    payload: Mapped[dict[str, Any]] = mapped_column(default=dict)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    claimed_by: Mapped[str | None] = mapped_column(String(64))
    claimed_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    error: Mapped[str | None] = mapped_column(String(2000))
    """The last failed attempt's traceback (kept until an attempt succeeds)."""
    retry_at: Mapped[datetime | None]
    """Not claimed before this time: a failed attempt's backoff, or a failed job's
    cool-down before its next round (`server.services.jobs.RetryPolicy`); a failed job
    with none is failed for good (until `coachlab jobs retry`)."""
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ClipCacheEntry(Base):
    """A rendered preference clip keyed by everything that determines it (task, true φ,
    candidate φ, start state, clip length, policy, camera, fps, resolution, pipeline code:
    `server.services.rendering.clip_key`), so sessions that need the same clip render it
    once. Holds what a query needs besides the MP4 (which lives under its sha256)."""

    __tablename__ = "clip_cache"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    sha256: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(Integer)
    frames: Mapped[int] = mapped_column(Integer)
    fps: Mapped[float] = mapped_column(Float)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    outcome: Mapped[dict[str, Any]]
    """`ClipOutcome.to_dict()` of the run (what simulated teachers judge)."""
    slices: Mapped[bytes] = mapped_column(LargeBinary)
    """npy bytes of the run's trajectory slices (what SI reads)."""
    format: Mapped[str] = mapped_column(String(8), default="mp4", server_default="mp4")
    """A ClipFormat, as `Clip.format`."""
    hits: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
