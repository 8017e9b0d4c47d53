"""The job queue in the store: enqueue once (by dedupe key), claim atomically, lease, finish.

Every statement on the jobs table is here. On PostgreSQL a claim is `SELECT ... FOR
UPDATE SKIP LOCKED`; on SQLite every transaction is BEGIN IMMEDIATE, which serialises
claims just as well.
"""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterable, Sequence
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import and_, insert, or_, select, update
from sqlalchemy.orm import Session

from server.db import sqlite_path
from server.models import Job, Query, StudySession, utcnow
from server.services.job_keys import JobKey
from server.statuses import SHOWN, JobKind, JobStatus

log = logging.getLogger("coachlab.jobs")
JOB_KINDS = tuple(JobKind)
MAX_ATTEMPTS = 3
CLAIM_WINDOW = 64
"""How many of the oldest claimable render jobs `claim_render` ranks."""
NEWCOMER_HOLD_S = 5.0
"""How long after joining a session not yet shown a query ranks behind sessions under
way (`claim_render`): bounds the extra wait a newcomer's first query can get."""


def enqueue(db: Session, kind: str, session_id: str, key: JobKey, payload: dict[str, Any]) -> bool:
    """Add a job unless one with `key` exists; True if added. `kind` is a JobKind (the queue
    itself takes any kind: its tests queue jobs no worker claims)."""
    dedupe_key = key.render()
    if db.scalar(select(Job.id).where(Job.dedupe_key == dedupe_key)) is not None:
        return False
    db.add(Job(kind=kind, session_id=session_id, dedupe_key=dedupe_key, payload=payload))
    db.flush()
    return True


def enqueue_new(
    db: Session, kind: str, session_id: str, key: JobKey, payload: dict[str, Any]
) -> None:
    """Add a job whose `key` the caller knows is new: one INSERT, no lookup (a duplicate
    key still fails, on the unique index)."""
    db.execute(
        insert(Job).values(
            kind=kind, session_id=session_id, dedupe_key=key.render(), payload=payload
        )
    )


def claim(db: Session, kind: str, worker_id: str, lease_s: float) -> Job | None:
    """The oldest queued job of `kind` (or one whose lease expired), marked running."""
    now = utcnow()
    stmt = (
        select(Job)
        .where(Job.kind == kind, _claimable(db, now, lease_s))
        .order_by(Job.id)
        .limit(1)
        .with_for_update(skip_locked=True)
    )
    job = db.scalar(stmt)
    if job is None:
        return None
    return mark_claimed(db, job, worker_id, now)


def _claimable(db: Session, now: datetime, lease_s: float) -> Any:
    """Queued, or running under a lease that ran out (its worker died)."""
    stale = _naive_if_needed(db, now - timedelta(seconds=lease_s))
    return or_(
        Job.status == JobStatus.QUEUED,
        and_(Job.status == JobStatus.RUNNING, Job.claimed_at < stale),
    )


def claim_render(db: Session, worker_id: str, lease_s: float) -> Job | None:
    """The render job to do next, marked running: needed work before speculative
    branches; then sessions already under way before those not shown a query yet; then
    the query closest to its participant (lead = its seq minus the session's answered
    count; 0: they are waiting for it now), then the oldest.

    One worker's 0.1-0.3 s clip is the unit of delay: a participant who has answered
    and waits never queues behind work for someone who is still watching a clip."""
    now = utcnow()
    rows = db.execute(
        select(Job, StudySession.answered)
        .join(StudySession, StudySession.id == Job.session_id)
        .where(Job.kind == JobKind.RENDER, _claimable(db, now, lease_s))
        .order_by(Job.id)
        .limit(CLAIM_WINDOW)
        .with_for_update(skip_locked=True, of=Job)
    ).all()
    if not rows:
        return None
    keys = {j.id: _known_key(j.dedupe_key) for j, _ in rows}
    pref_seq = _preference_seqs(db, keys.values())
    fresh = _newcomers(db, rows, now)

    def rank(row: Any) -> tuple[bool, bool, int, int]:
        job, answered = row
        key = keys[job.id]
        lead = None if key is None else key.lead(int(answered), pref_seq)
        return (
            key is not None and key.speculative,
            job.session_id in fresh,
            1 << 30 if lead is None else lead,
            job.id,
        )

    return mark_claimed(db, min(rows, key=rank)[0], worker_id, now)


def _known_key(dedupe_key: str) -> JobKey | None:
    """The job's key; None (ranked as needed work, lead unknown) for one this version
    cannot parse, so a stray row never stops the render queue."""
    try:
        return JobKey.parse(dedupe_key)
    except ValueError:
        log.warning("render job with an unknown key %r", dedupe_key)
        return None


def _preference_seqs(db: Session, keys: Iterable[JobKey | None]) -> dict[str, int]:
    """The seq of each preference query the render jobs with `keys` draw clips of."""
    ids = [k.query_id for k in keys if k is not None and k.query_id is not None]
    if not ids:
        return {}
    return {
        qid: seq for qid, seq in db.execute(select(Query.id, Query.seq).where(Query.id.in_(ids)))
    }


def _newcomers(db: Session, rows: Sequence[Any], now: datetime) -> set[str]:
    """Sessions not shown a query yet that joined under NEWCOMER_HOLD_S ago.

    They wait behind sessions already under way: after a burst of joins the first
    participants get going while later ones wait a little longer for their first query,
    instead of every joined participant's next query coming late."""
    fresh = {j.session_id for j, answered in rows if int(answered) == 0}
    if not fresh:
        return fresh
    since = _naive_if_needed(db, now - timedelta(seconds=NEWCOMER_HOLD_S))
    fresh = set(
        db.scalars(
            select(StudySession.id).where(
                StudySession.id.in_(fresh), StudySession.created_at > since
            )
        )
    )
    if not fresh:
        return fresh
    shown = db.scalars(
        select(Query.session_id)
        .where(Query.session_id.in_(fresh), Query.status.in_(SHOWN))
        .distinct()
    )
    return fresh - set(shown)


def mark_claimed(db: Session, job: Job, worker_id: str, now: datetime) -> Job:
    """`job` is running under `worker_id` from `now` (one more attempt)."""
    job.status = JobStatus.RUNNING
    job.claimed_by = worker_id
    job.claimed_at = now
    job.attempts += 1
    db.flush()
    return job


def finish(job: Job, error: str | None = None) -> None:
    """Mark done, or failed after MAX_ATTEMPTS (else back to the queue)."""
    job.finished_at = utcnow()
    if error is None:
        job.status = JobStatus.DONE
        job.error = None
    else:
        job.error = error[-2000:]
        job.status = JobStatus.FAILED if job.attempts >= MAX_ATTEMPTS else JobStatus.QUEUED


def renew_lease(db: Session, job_id: int, worker_id: str) -> None:
    """Restart the lease of job `job_id` while `worker_id` still holds it."""
    db.execute(
        update(Job)
        .where(Job.id == job_id, Job.claimed_by == worker_id, Job.status == JobStatus.RUNNING)
        .values(claimed_at=utcnow())
    )


def finish_held(db: Session, job_id: int, worker_id: str) -> None:
    """Mark job `job_id` done if `worker_id` still holds it (a leased job whose lease ran
    out may have been claimed again meanwhile: then its new holder finishes it)."""
    job = db.get(Job, job_id, with_for_update=True)
    assert job is not None
    if job.claimed_by == worker_id and job.status == JobStatus.RUNNING:
        finish(job)


def fail(db: Session, job_id: int, error: str) -> None:
    """Record a failed attempt at job `job_id` (see `finish`). A job no longer running
    (its claim rolled back with the failed transaction) counts the attempt here."""
    job = db.get(Job, job_id)
    if job is not None:
        job.attempts += 0 if job.status == JobStatus.RUNNING else 1
        finish(job, error)


class QueuePeek:
    """A cheap 'is there a queued job of `kind`?' for an idle worker on SQLite: a plain
    read on its own connection (WAL readers take no lock), where a claim is a BEGIN
    IMMEDIATE write transaction that queues behind every writer. Not usable on other
    databases."""

    def __init__(self, database_url: str, kind: str) -> None:
        self.kind = kind
        self._conn: sqlite3.Connection | None = None
        path = sqlite_path(database_url)
        self._path = str(path) if path is not None else ""

    @property
    def usable(self) -> bool:
        return bool(self._path)

    def queued(self) -> bool:
        try:
            if self._conn is None:
                self._conn = sqlite3.connect(
                    self._path, timeout=1.0, isolation_level=None, check_same_thread=False
                )
            row = self._conn.execute(
                "SELECT 1 FROM jobs WHERE kind = ? AND status = ? LIMIT 1",
                (self.kind, JobStatus.QUEUED),
            ).fetchone()
        except sqlite3.Error:
            return True  # let the real claim find out
        return row is not None


def _naive_if_needed(db: Session, t: datetime) -> datetime:
    # SQLite stores naive datetimes (UTC here); compare like with like.
    bind = db.get_bind()
    return t.replace(tzinfo=None) if bind.dialect.name == "sqlite" else t
