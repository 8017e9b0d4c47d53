"""The job queue in the store: enqueue once (by dedupe key), claim atomically, lease, finish,
retry with backoff.

Every statement on the jobs table is here. On PostgreSQL a claim is `SELECT ... FOR
UPDATE SKIP LOCKED`; on SQLite every transaction is BEGIN IMMEDIATE, which serialises
claims just as well.

A failed attempt is retried (`RetryPolicy`): at once, then after a growing backoff; after
a round of attempts the job is `failed` and waits a longer, growing cool-down before its
next round, a bounded number of rounds; then it stays failed until an operator re-runs it
(`requeue_failed`, `coachlab jobs retry`). A claim takes no job before its `retry_at`.
"""

from __future__ import annotations

import logging
import os
import re
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any, ClassVar

from sqlalchemy import and_, insert, or_, select, update
from sqlalchemy.orm import Session

from server.db import sqlite_path
from server.models import Job, Query, StudySession, utcnow
from server.services.health import ReadConnection, storage_down
from server.services.job_keys import JobKey, KeyKind
from server.statuses import SHOWN, JobKind, JobStatus

log = logging.getLogger("coachlab.jobs")
JOB_KINDS = tuple(JobKind)


@dataclass(frozen=True)
class RetryPolicy:
    """When a failed job is tried again. Within a round the first retry is at once (a
    worker that crashed, a one-off blip), the next ones after `base_s`, 2 `base_s`, 4
    `base_s`, ... (at most `cap_s`). After `attempts` failed attempts the round is over:
    the job is `failed` and its next round starts after `cooldown_s`, doubling each round
    (at most `cooldown_cap_s`); after `rounds` rounds it is failed for good.

    The defaults ride out a fault of up to ~45 min (cool-downs 30 s ... 15 min, 8 rounds
    of 5 attempts) at the cost of 40 attempts of a job that can never succeed. Each can
    be set in the environment (`from_env`)."""

    attempts: int = 5
    base_s: float = 1.0
    cap_s: float = 30.0
    cooldown_s: float = 30.0
    cooldown_cap_s: float = 900.0
    rounds: int = 8

    ENV: ClassVar[dict[str, str]] = {
        "attempts": "COACHLAB_JOB_ATTEMPTS",
        "base_s": "COACHLAB_JOB_RETRY_BASE_S",
        "cap_s": "COACHLAB_JOB_RETRY_CAP_S",
        "cooldown_s": "COACHLAB_JOB_COOLDOWN_S",
        "cooldown_cap_s": "COACHLAB_JOB_COOLDOWN_CAP_S",
        "rounds": "COACHLAB_JOB_ROUNDS",
    }

    def __post_init__(self) -> None:
        if self.attempts < 1 or self.rounds < 1:
            raise ValueError(f"a retry policy needs attempts >= 1 and rounds >= 1: {self}")
        if min(self.base_s, self.cap_s, self.cooldown_s, self.cooldown_cap_s) < 0:
            raise ValueError(f"retry delays are >= 0: {self}")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> RetryPolicy:
        """The defaults, with any of `ENV`'s variables that are set in `env` (default: the
        process environment)."""
        env = os.environ if env is None else env
        over: dict[str, Any] = {}
        for name, var in cls.ENV.items():
            if env.get(var):
                kind = int if name in ("attempts", "rounds") else float
                try:
                    over[name] = kind(env[var])
                except ValueError:
                    raise ValueError(f"{var}={env[var]!r} is not a number") from None
        return cls(**over)

    @property
    def max_attempts(self) -> int:
        """Attempts before a job is failed for good."""
        return self.attempts * self.rounds

    def delay(self, attempts: int) -> tuple[bool, float | None]:
        """After `attempts` failed attempts: (is the round over, seconds until the next
        attempt or None for never)."""
        within = attempts % self.attempts
        if within:  # still in the round: at once, then base, 2 base, ...
            return False, 0.0 if within == 1 else min(self.base_s * 2 ** (within - 2), self.cap_s)
        done = attempts // self.attempts
        if done >= self.rounds:
            return True, None
        return True, min(self.cooldown_s * 2 ** (done - 1), self.cooldown_cap_s)


POLICY = RetryPolicy.from_env()
"""The policy of this process (`RetryPolicy.from_env` at import)."""
MAX_ATTEMPTS = POLICY.max_attempts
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
    """The oldest queued job of `kind` (or one whose lease expired), marked running; jobs
    of pooled sessions (no participant waits on them yet) after everyone else's."""
    now = utcnow()
    stmt = (
        select(Job)
        .join(StudySession, StudySession.id == Job.session_id)
        .where(Job.kind == kind, _claimable(db, now, lease_s))
        .order_by(StudySession.pooled, Job.id)
        .limit(1)
        .with_for_update(skip_locked=True, of=Job)
    )
    job = db.scalar(stmt)
    if job is None:
        return None
    return mark_claimed(db, job, worker_id, now)


def peek(db: Session, kind: str, lease_s: float) -> Job | None:
    """The job `claim` would take next, left as it is (a worker prepares for it)."""
    return db.scalar(
        select(Job)
        .join(StudySession, StudySession.id == Job.session_id)
        .where(Job.kind == kind, _claimable(db, utcnow(), lease_s))
        .order_by(StudySession.pooled, Job.id)
        .limit(1)
    )


def _claimable(db: Session, now: datetime, lease_s: float) -> Any:
    """Queued and due, failed with its next round due, or running under a lease that ran
    out (its worker died)."""
    stale = _naive_if_needed(db, now - timedelta(seconds=lease_s))
    due = _naive_if_needed(db, now)
    return or_(
        and_(Job.status == JobStatus.QUEUED, or_(Job.retry_at.is_(None), Job.retry_at <= due)),
        and_(Job.status == JobStatus.FAILED, Job.retry_at.is_not(None), Job.retry_at <= due),
        and_(Job.status == JobStatus.RUNNING, Job.claimed_at < stale),
    )


def claim_render(db: Session, worker_id: str, lease_s: float) -> Job | None:
    """The render job to do next, marked running: work for participants before work
    for pooled sessions (`server.services.pool`); needed work before speculative
    branches; then sessions already under way before those not shown a query yet; then
    the query closest to its participant (lead = its seq minus the session's answered
    count; 0: they are waiting for it now), then the oldest.

    One worker's 0.1-0.3 s clip is the unit of delay: a participant who has answered
    and waits never queues behind work for someone who is still watching a clip."""
    now = utcnow()
    rows = db.execute(
        select(Job, StudySession.answered, StudySession.pooled)
        .join(StudySession, StudySession.id == Job.session_id)
        .where(Job.kind == JobKind.RENDER, _claimable(db, now, lease_s))
        .order_by(StudySession.pooled, Job.id)  # a big pool never crowds the window
        .limit(CLAIM_WINDOW)
        .with_for_update(skip_locked=True, of=Job)
    ).all()
    if not rows:
        return None
    keys = {j.id: _known_key(j.dedupe_key) for j, _, _ in rows}
    pref_seq = _preference_seqs(db, keys.values())
    fresh = _newcomers(db, rows, now)

    def rank(row: Any) -> tuple[bool, bool, bool, int, int]:
        job, answered, pooled = row
        key = keys[job.id]
        lead = None if key is None else key.lead(int(answered), pref_seq)
        return (
            bool(pooled),  # preparing the pool waits for everyone under way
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
    fresh = {j.session_id for j, answered, _ in rows if int(answered) == 0}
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


def finish(job: Job, error: str | None = None, policy: RetryPolicy | None = None) -> None:
    """Mark done; or, after a failed attempt, queued again for its retry (`policy`, default
    POLICY: at once or after a backoff), or failed with the cool-down of its next round
    (`retry_at`), or failed for good (no `retry_at`)."""
    now = utcnow()
    job.finished_at = now
    if error is None:
        job.status = JobStatus.DONE
        job.error = None
        job.retry_at = None
        return
    job.error = error[-2000:]
    round_over, wait_s = (policy or POLICY).delay(job.attempts)
    job.status = JobStatus.FAILED if round_over else JobStatus.QUEUED
    job.retry_at = None if wait_s is None else now + timedelta(seconds=wait_s)
    if round_over:
        when = "no retry left" if job.retry_at is None else f"next round at {job.retry_at:%X}"
        log.warning(
            "%s job %s failed after %d attempts (%s): %s",
            job.kind,
            job.id,
            job.attempts,
            when,
            short_error(job.error),
        )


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


def fail(db: Session, job_id: int, error: str, worker_id: str | None = None) -> None:
    """Record `worker_id`'s failed attempt at job `job_id` (see `finish`). A job no longer
    running (its claim rolled back with the failed transaction) counts the attempt here.
    A job that is done, or running under another worker (a lease that ran out was
    claimed again), is its new holder's: left as it is."""
    job = db.get(Job, job_id, with_for_update=True)
    if job is None or job.status == JobStatus.DONE:
        return
    if job.status == JobStatus.RUNNING and worker_id is not None and job.claimed_by != worker_id:
        return
    job.attempts += 0 if job.status == JobStatus.RUNNING else 1
    finish(job, error)


def requeue_failed(
    db: Session, *, study_id: str | None = None, session_id: str | None = None
) -> list[Job]:
    """Queue every failed job (of `session_id`, of the sessions of `study_id`, or all)
    for a fresh set of rounds now: what an operator does once a fault's cause is fixed.
    The last error stays until an attempt succeeds. Returns the jobs, oldest first."""
    stmt = select(Job).where(Job.status == JobStatus.FAILED).order_by(Job.id)
    if session_id is not None:
        stmt = stmt.where(Job.session_id == session_id)
    if study_id is not None:
        ids = select(StudySession.id).where(StudySession.study_id == study_id)
        stmt = stmt.where(Job.session_id.in_(ids))
    out = list(db.scalars(stmt.with_for_update()))
    for job in out:
        job.status = JobStatus.QUEUED
        job.retry_at = None
        job.attempts = 0
    db.flush()
    return out


@dataclass(frozen=True)
class Stall:
    """A job the participant's next query waits for whose last attempt failed, and which is
    not being retried right now: it waits for its `retry_at`, or (None) for an operator."""

    job_id: int
    kind: KeyKind | None
    """What the job does (None: a key this version cannot parse)."""
    error: str
    """`short_error` of its last attempt."""
    attempts: int
    retry_at: datetime | None


def stalls(db: Session, session_id: str, seq: int, now: datetime | None = None) -> list[Stall]:
    """What holds up query `seq` of session `session_id`, terminal ones first, then by
    `retry_at`: its failed render jobs waiting for a retry, and the session's failed
    update jobs (an answer not applied, a first model version not made: the next query
    is planned by them). Speculative renders hold up nothing (the update that decides a
    step renders its branch itself); jobs of other queries neither. Empty when nothing
    failed or every failed job is due (about to be retried) or running again."""
    now = now or utcnow()
    rows = db.execute(
        select(Job.id, Job.dedupe_key, Job.status, Job.error, Job.attempts, Job.retry_at).where(
            Job.session_id == session_id,
            Job.status.in_((JobStatus.QUEUED, JobStatus.FAILED)),
            Job.error.is_not(None),
        )
    ).all()
    if not rows:
        return []
    keys = {r.id: _known_key(r.dedupe_key) for r in rows}
    pref_seq = _preference_seqs(db, keys.values())
    out = []
    for r in rows:
        key = keys[r.id]
        if key is not None and not _holds_up(key, seq, pref_seq):
            continue
        retry_at = r.retry_at
        if retry_at is not None:
            retry_at = retry_at if retry_at.tzinfo else retry_at.replace(tzinfo=now.tzinfo)
            if retry_at <= now:
                continue  # due: a worker takes it at its next claim
        elif r.status == JobStatus.QUEUED:
            continue  # queued with no wait: retried at the next claim
        kind = None if key is None else key.kind
        out.append(Stall(r.id, kind, short_error(r.error), r.attempts, retry_at))
    out.sort(key=lambda s: (s.retry_at is not None, s.retry_at or now, s.job_id))
    return out


def _holds_up(key: JobKey, seq: int, pref_seq: dict[str, int]) -> bool:
    if key.kind in (KeyKind.ANSWER, KeyKind.STREAM_INIT):
        return True
    if key.speculative:
        return False
    if key.seq is not None:
        return key.seq == seq
    return key.query_id is not None and pref_seq.get(key.query_id) == seq


_QUOTED_PATH = re.compile(r"""(['"])(?:[A-Za-z]:)?[/\\][^'"]*\1""")


def short_error(error: str | None, *, paths: bool = False) -> str:
    """The last line of a traceback (the exception and its message), at most 200
    characters; quoted file paths elided unless `paths` (what a participant may be told
    about a failed job does not map the server's disk)."""
    lines = [ln.strip() for ln in (error or "").splitlines() if ln.strip()]
    last = lines[-1] if lines else "unknown error"
    return (last if paths else _QUOTED_PATH.sub("'…'", last))[:200]


class QueuePeek:
    """A cheap 'is there a queued job of `kind`?' for an idle worker on SQLite: a plain
    read on its own connection (WAL readers take no lock), where a claim is a BEGIN
    IMMEDIATE write transaction that queues behind every writer. Not usable on other
    databases."""

    def __init__(self, database_url: str, kind: str) -> None:
        self.kind = kind
        path = sqlite_path(database_url)
        self._path = str(path) if path is not None else ""
        self._reader = ReadConnection(self._path, timeout=1.0)

    @property
    def usable(self) -> bool:
        return bool(self._path)

    def _connection(self) -> sqlite3.Connection:
        # None while the storage refuses writes (server.services.health): closed, so a
        # read-only connection cannot outlive the outage.
        conn = self._reader.get()
        if conn is None:
            raise sqlite3.OperationalError("the database storage refused a write")
        return conn

    def next_init(self) -> tuple[float | None, int, str] | None:
        """(true φ, seed, study config JSON) of the session whose first-version job a
        claim would take next, if the next queued job is one; else (or on any error)
        None. A hint for preparing the job (`SysidRole._prepare_probe`), not a claim."""
        try:
            now = utcnow().replace(tzinfo=None).isoformat(sep=" ", timespec="microseconds")
            row = (
                self._connection()
                .execute(
                    "SELECT j.dedupe_key, s.true_phi, s.seed, st.config FROM jobs j "
                    "JOIN sessions s ON s.id = j.session_id JOIN studies st ON st.id = s.study_id "
                    "WHERE j.kind = ? AND j.status = ? AND (j.retry_at IS NULL OR j.retry_at <= ?) "
                    "ORDER BY s.pooled, j.id LIMIT 1",
                    (self.kind, JobStatus.QUEUED, now),
                )
                .fetchone()
            )
        except sqlite3.Error:
            return None
        if row is None or JobKey.parse(str(row[0])).kind is not KeyKind.STREAM_INIT:
            return None
        return row[1], int(row[2]), str(row[3])

    def queued(self) -> bool:
        try:
            # SQLite keeps datetimes as ISO text (UTC), which compares in time order.
            now = utcnow().replace(tzinfo=None).isoformat(sep=" ", timespec="microseconds")
            row = (
                self._connection()
                .execute(
                    "SELECT 1 FROM jobs WHERE kind = ? AND ((status = ? AND "
                    "(retry_at IS NULL OR retry_at <= ?)) OR (status = ? AND retry_at <= ?)) "
                    "LIMIT 1",
                    (self.kind, JobStatus.QUEUED, now, JobStatus.FAILED, now),
                )
                .fetchone()
            )
        except sqlite3.Error:
            # Let the real claim find out, except while the storage refuses writes: then
            # the worker's claim every FULL_CLAIM_EVERY_S is what tries it again.
            return not storage_down()
        return row is not None


def _naive_if_needed(db: Session, t: datetime) -> datetime:
    # SQLite stores naive datetimes (UTC here); compare like with like.
    bind = db.get_bind()
    return t.replace(tzinfo=None) if bind.dialect.name == "sqlite" else t
