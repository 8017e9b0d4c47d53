"""A worker loop per job kind; run in-process (threads) by `coachlab serve`, or standalone."""

from __future__ import annotations

import logging
import os
import socket
import sqlite3
import threading
import time
import traceback
from collections.abc import Callable
from datetime import timedelta
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from server.db import make_engine, make_session_factory, transaction
from server.models import Job, Query, StudySession, utcnow
from server.payloads import FeedbackRenderJob, render_job
from server.services import jobs
from server.services.job_keys import JobKey
from server.settings import Settings
from server.statuses import SHOWN, JobKind, JobStatus

log = logging.getLogger("coachlab.worker")
Handler = Callable[[sessionmaker[Session], Job], None]
CLAIM_WINDOW = 64
"""How many of the oldest claimable render jobs `claim_render` ranks."""
NEWCOMER_HOLD_S = 5.0
"""How long after joining a session not yet shown a query ranks behind sessions under
way (`claim_render`): bounds the extra wait a newcomer's first query can get."""
FULL_CLAIM_EVERY_S = 1.0
"""An idle worker that only peeks (SQLite) still tries a real claim this often, so a
job whose lease ran out (its worker died) is picked up too."""


def claim_render(db: Session, worker_id: str, lease_s: float) -> Job | None:
    """The render job to do next, marked running: needed work before speculative
    branches; then sessions already under way before those not shown a query yet; then
    the query closest to its participant (lead = its seq minus the session's answered
    count; 0: they are waiting for it now), then the oldest.

    One worker's 0.1-0.3 s clip is the unit of delay: a participant who has answered
    and waits never queues behind work for someone who is still watching a clip."""
    now = utcnow()
    stale = now - timedelta(seconds=lease_s)
    if db.get_bind().dialect.name == "sqlite":
        stale = stale.replace(tzinfo=None)  # SQLite stores naive UTC datetimes
    rows = db.execute(
        select(Job, StudySession.answered)
        .join(StudySession, StudySession.id == Job.session_id)
        .where(
            Job.kind == JobKind.RENDER,
            or_(
                Job.status == JobStatus.QUEUED,
                and_(Job.status == JobStatus.RUNNING, Job.claimed_at < stale),
            ),
        )
        .order_by(Job.id)
        .limit(CLAIM_WINDOW)
        .with_for_update(skip_locked=True, of=Job)
    ).all()
    if not rows:
        return None
    keys = {j.id: _known_key(j.dedupe_key) for j, _ in rows}
    pref_ids = [k.query_id for k in keys.values() if k is not None and k.query_id is not None]
    pref_seq: dict[str, int] = {}
    if pref_ids:
        pref_seq = {
            qid: seq
            for qid, seq in db.execute(select(Query.id, Query.seq).where(Query.id.in_(pref_ids)))
        }

    # Sessions that have not been shown a query yet wait behind those that have, for at
    # most NEWCOMER_HOLD_S after joining: after a burst of joins the first participants
    # get going while later ones wait a little longer for their first query, instead of
    # every joined participant's next query coming late.
    fresh = {j.session_id for j, answered in rows if int(answered) == 0}
    if fresh:
        since = now - timedelta(seconds=NEWCOMER_HOLD_S)
        if db.get_bind().dialect.name == "sqlite":
            since = since.replace(tzinfo=None)
        fresh = set(
            db.scalars(
                select(StudySession.id).where(
                    StudySession.id.in_(fresh), StudySession.created_at > since
                )
            )
        )
    if fresh:
        fresh -= set(
            db.scalars(
                select(Query.session_id)
                .where(Query.session_id.in_(fresh), Query.status.in_(SHOWN))
                .distinct()
            )
        )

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

    return jobs.mark_claimed(db, min(rows, key=rank)[0], worker_id, now)


def _known_key(dedupe_key: str) -> JobKey | None:
    """The job's key; None (ranked as needed work, lead unknown) for one this version
    cannot parse, so a stray row never stops the render queue."""
    try:
        return JobKey.parse(dedupe_key)
    except ValueError:
        log.warning("render job with an unknown key %r", dedupe_key)
        return None


class _Peek:
    """A cheap 'is there a queued job?' for an idle worker on SQLite: a plain read on
    its own connection (WAL readers take no lock), where a claim is a BEGIN IMMEDIATE
    write transaction that queues behind every writer. None on other databases."""

    def __init__(self, settings: Settings, kind: str) -> None:
        self.kind = kind
        self._conn: sqlite3.Connection | None = None
        prefix = "sqlite:///"
        url = settings.database_url
        if url.startswith(prefix) and url[len(prefix) :] not in ("", ":memory:"):
            self._path = url[len(prefix) :]
        else:
            self._path = ""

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


class Worker:
    """Claims jobs of one kind and processes them until `stop` is set."""

    def __init__(
        self, kind: str, settings: Settings, factory: sessionmaker[Session] | None = None
    ) -> None:
        if kind not in jobs.JOB_KINDS:
            raise ValueError(f"worker kind must be one of {jobs.JOB_KINDS}, got {kind!r}")
        self.kind = kind
        self.settings = settings
        self.factory = factory or make_session_factory(make_engine(settings))
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{kind}:{threading.get_ident()}"
        self.stop = threading.Event()
        self.processed = 0
        self._ctx: Any = None
        self._push: dict[str, bool] = {}

    # -- per-kind setup -----------------------------------------------------------------
    def _setup(self) -> None:
        import torch

        torch.set_num_threads(1)
        from server.services.sim import PreferenceSimulator, load_controller

        self._controllers: dict[str, tuple[Any, str]] = {}

        def controller_for(task: str) -> Any:
            if task not in self._controllers:
                self._controllers[task] = load_controller(task, self.settings.models_dir)
            return self._controllers[task][0]

        self._controller_for = controller_for
        if self.kind == JobKind.RENDER:
            from server.services.sim import FeedbackSimulator, server_renderer

            s = self.settings
            self._renderer = server_renderer(s.clip_root, s.render_width, s.render_height)
            self._feedback = FeedbackSimulator(self._renderer, controller_for("wipe"))
            self._preference = PreferenceSimulator(self._renderer, controller_for)
        elif self.kind == JobKind.SYSID:
            self._probe = PreferenceSimulator(None, controller_for)

    def label(self, task: str) -> str:
        self._controller_for(task)
        return self._controllers[task][1]

    # -- the loop -----------------------------------------------------------------------
    def run_once(self) -> bool:
        """Claim and process one job; False when there was none."""
        if self.kind == JobKind.RENDER:
            return self._run_render()
        return self._run_update()

    def _run_update(self) -> bool:
        """Claim, apply and finish in ONE transaction: the new model version, the answer's
        applied_at, the next query and the job's 'done' commit together or not at all. A
        worker killed mid-update leaves the job queued (its claim rolls back with it)."""
        from server.services.coach_updates import coach_job
        from server.services.sysid_updates import sysid_job

        job_id = None
        try:
            with transaction(self.factory) as db:
                job = jobs.claim(db, self.kind, self.worker_id, self.settings.job_lease_s)
                if job is None:
                    return False
                job_id = job.id
                # Serialise one session's updates (coach and sysid both write its state):
                # a row lock on PostgreSQL; SQLite's BEGIN IMMEDIATE already serialises.
                db.get(StudySession, job.session_id, with_for_update=True)
                if self.kind == JobKind.COACH:
                    coach_job(db, job, self.settings)
                else:
                    sysid_job(db, job, self.settings, self._probe_rollout)
                jobs.finish(job)
        except Exception:
            if job_id is None:
                raise
            self._fail(job_id, traceback.format_exc())
        self.processed += 1
        return True

    def _probe_rollout(
        self, task: str, phi: float, belief: float, seed: int, ticks: int | None
    ) -> Any:
        return self._probe.rollout(task, phi, belief, seed, ticks, render=False)

    def _run_render(self) -> bool:
        from server.services.rendering import render_feedback, render_preference

        with transaction(self.factory) as db:
            job = claim_render(db, self.worker_id, self.settings.job_lease_s)
            if job is None:
                return False
            db.expunge(job)
        # Rendering commits clip by clip outside the claim, so the claim is a lease that
        # a heartbeat renews; a killed worker's job is re-claimed once the lease runs out
        # (rendering is idempotent: each step re-checks what is already stored).
        beat = _Heartbeat(self.factory, job.id, self.worker_id, self.settings.job_lease_s)
        beat.start()
        try:
            if isinstance(render_job(job.payload), FeedbackRenderJob):
                render_feedback(self.factory, job, self._feedback, self.label("wipe"))
            else:
                task = "push" if self._is_push(job) else "wipe"
                render_preference(self.factory, job, self._preference, self.label(task))
            beat.stop()
            with transaction(self.factory) as db:
                fresh = db.get(Job, job.id, with_for_update=True)
                assert fresh is not None
                if fresh.claimed_by == self.worker_id and fresh.status == JobStatus.RUNNING:
                    jobs.finish(fresh)
        except Exception:
            beat.stop()
            self._fail(job.id, traceback.format_exc())
        self.processed += 1
        return True

    def _is_push(self, job: Job) -> bool:
        """A session's task never changes: asked once per session, not once per clip."""
        hit = self._push.get(job.session_id)
        if hit is None:
            with transaction(self.factory) as db:
                s = db.get(StudySession, job.session_id)
                hit = s is not None and s.study.task == "push"
            if len(self._push) > 4096:
                self._push.clear()
            self._push[job.session_id] = hit
        return hit

    def _fail(self, job_id: int, error: str) -> None:
        log.error("%s job %s failed:\n%s", self.kind, job_id, error)
        with transaction(self.factory) as db:
            job = db.get(Job, job_id)
            if job is not None:
                job.attempts += 0 if job.status == JobStatus.RUNNING else 1
                jobs.finish(job, error)

    def run(self) -> None:
        self._setup()
        if self.kind == JobKind.RENDER:  # pay the cold start (GL context, envs, encoder) now
            self._preference.warm_up()
        peek = _Peek(self.settings, self.kind)
        last_claim = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if peek.usable and now - last_claim < FULL_CLAIM_EVERY_S and not peek.queued():
                self.stop.wait(self.settings.worker_poll_s)
                continue
            last_claim = now
            try:
                busy = self.run_once()
            except Exception:
                log.exception("%s worker loop error", self.kind)
                busy = False
            if not busy:
                self.stop.wait(self.settings.worker_poll_s)


class _Heartbeat:
    """Renews a claimed job's lease (claimed_at) every lease/3 s while this worker holds it."""

    def __init__(
        self, factory: sessionmaker[Session], job_id: int, worker_id: str, lease_s: float
    ) -> None:
        self.factory = factory
        self.job_id = job_id
        self.worker_id = worker_id
        self.every = max(lease_s / 3.0, 0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="coachlab-lease", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            try:
                with transaction(self.factory) as db:
                    db.execute(
                        update(Job)
                        .where(
                            Job.id == self.job_id,
                            Job.claimed_by == self.worker_id,
                            Job.status == JobStatus.RUNNING,
                        )
                        .values(claimed_at=utcnow())
                    )
            except Exception:  # a missed beat only shortens the lease
                log.exception("lease heartbeat for job %s failed", self.job_id)


def start_threads(settings: Settings, kinds: tuple[str, ...] = jobs.JOB_KINDS) -> list[Worker]:
    """Start one daemon thread per worker kind; set each `.stop` to end them."""
    workers = [Worker(k, settings) for k in kinds]
    for w in workers:
        threading.Thread(target=w.run, name=f"coachlab-{w.kind}", daemon=True).start()
    return workers
