"""The job queue in the store: enqueue once (by dedupe key), claim atomically.

On PostgreSQL the claim is `SELECT ... FOR UPDATE SKIP LOCKED`; on SQLite every
transaction is BEGIN IMMEDIATE, which serialises claims just as well.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import and_, insert, or_, select
from sqlalchemy.orm import Session

from server.models import Job, utcnow
from server.services.job_keys import JobKey
from server.statuses import JobKind, JobStatus

JOB_KINDS = tuple(JobKind)
MAX_ATTEMPTS = 3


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
    stale = now - timedelta(seconds=lease_s)
    stmt = (
        select(Job)
        .where(
            Job.kind == kind,
            or_(
                Job.status == JobStatus.QUEUED,
                and_(Job.status == JobStatus.RUNNING, Job.claimed_at < _naive_if_needed(db, stale)),
            ),
        )
        .order_by(Job.id)
        .limit(1)
        .with_for_update(skip_locked=True)
    )
    job = db.scalar(stmt)
    if job is None:
        return None
    return mark_claimed(db, job, worker_id, now)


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


def _naive_if_needed(db: Session, t: datetime) -> datetime:
    # SQLite stores naive datetimes (UTC here); compare like with like.
    bind = db.get_bind()
    return t.replace(tzinfo=None) if bind.dialect.name == "sqlite" else t
