"""Long-poll for GET next: hold a request until its query is ready, without busy polling;
and what to answer instead of "rendering" when the query waits on a failed job.

Queries turn ready in the render workers (other processes), so the API cannot be told;
instead one poller per app checks, every `poll_s`, all the (session, seq) pairs that
requests are waiting for in ONE small read, and wakes those whose query is ready. A
waiting request holds no database transaction and no threadpool thread, so a few
hundred of them cost one query per `poll_s`, where clients that poll cost a request
each (auth, a transaction, JSON) every few tens of milliseconds.

A query whose job failed is not "rendering" (202) but held up (`held_up`): 503 with the
reason and Retry-After while a retry is scheduled, 500 once no automatic retry is left.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from dataclasses import dataclass
from datetime import datetime

from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select, tuple_
from sqlalchemy.orm import Session, sessionmaker

from server.models import Query, utcnow
from server.services import jobs
from server.services.health import ReadConnection
from server.services.job_keys import KeyKind
from server.statuses import QueryStatus

log = logging.getLogger("coachlab.waiting")
MAX_WAIT_S = 10.0
"""The longest a GET next may ask to be held (`wait_s`)."""
POLL_S = 0.02
"""How often the poller looks while anyone waits (about a render worker's poll)."""

Key = tuple[str, int]


class ReadyWaiter:
    """Wakes `wait(session_id, seq, timeout)` once that query's status is 'ready'."""

    def __init__(
        self, factory: sessionmaker[Session], poll_s: float = POLL_S, sqlite_path: str = ""
    ) -> None:
        self.factory = factory
        self.poll_s = poll_s
        self.sqlite_path = sqlite_path
        """On SQLite, poll on a plain read connection of this file: a WAL reader takes no
        lock, where a session of the app's engine begins every transaction IMMEDIATE
        (a write lock that render workers storing clips would queue behind)."""
        self._reader: ReadConnection | None = None
        self._waiters: dict[Key, set[asyncio.Event]] = {}
        self._task: asyncio.Task[None] | None = None
        self.checks = 0
        """How many polls of the store this waiter made (tests and docs count them)."""

    @property
    def waiting(self) -> int:
        return sum(len(v) for v in self._waiters.values())

    async def wait(self, session_id: str, seq: int, timeout_s: float) -> bool:
        """True once the query is ready (or may be: the caller re-reads), False on timeout."""
        key = (session_id, seq)
        ev = asyncio.Event()
        self._waiters.setdefault(key, set()).add(ev)
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._run())
        try:
            async with asyncio.timeout(timeout_s):
                await ev.wait()
            return True
        except TimeoutError:
            return False
        finally:
            evs = self._waiters.get(key)
            if evs is not None:
                evs.discard(ev)
                if not evs:
                    del self._waiters[key]

    async def _run(self) -> None:
        while self._waiters:
            await asyncio.sleep(self.poll_s)
            keys = list(self._waiters)
            if not keys:
                break
            try:
                ready = await run_in_threadpool(self._ready, keys)
            except Exception:  # a failed poll only delays: the requests time out at worst
                log.exception("polling for ready queries failed")
                continue
            for key in ready:
                for ev in self._waiters.get(key, ()):
                    ev.set()

    def _ready(self, keys: list[Key]) -> set[Key]:
        self.checks += 1
        if self.sqlite_path:
            return self._ready_sqlite(keys)
        with self.factory() as db:
            rows = db.execute(
                select(Query.session_id, Query.seq).where(
                    tuple_(Query.session_id, Query.seq).in_(keys), Query.status == QueryStatus.READY
                )
            ).all()
            db.rollback()
        return {(str(s), int(q)) for s, q in rows}

    def _ready_sqlite(self, keys: list[Key]) -> set[Key]:
        if self._reader is None:
            self._reader = ReadConnection(self.sqlite_path, timeout=5.0)
        conn = self._reader.get()
        if conn is None:  # the storage refuses writes: nothing new until it takes them
            return set()
        sessions = sorted({s for s, _ in keys})
        marks = ",".join("?" * len(sessions))
        rows = conn.execute(
            f"SELECT session_id, seq FROM queries WHERE status = ? AND session_id IN ({marks})",
            [QueryStatus.READY, *sessions],
        ).fetchall()
        return {(str(s), int(q)) for s, q in rows} & set(keys)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


_SOMETHING = "a job this query needs failed"
_WHAT = {
    KeyKind.PREFERENCE_CLIP: "the clips for this query could not be rendered",
    KeyKind.FEEDBACK_BRANCH: "the clip for this step could not be rendered",
    KeyKind.ANSWER: "your last answer is stored, but the robot's model could not be "
    "updated with it",
    KeyKind.STREAM_INIT: "this session could not be set up",
}


@dataclass(frozen=True)
class HeldUp:
    """GET next's reply when the next query waits on a failed job."""

    status_code: int
    """503 while a retry is scheduled, 500 once none is left."""
    detail: str
    retry_after_s: int | None
    """Seconds until the retry (the Retry-After header), None when none is scheduled."""


def held_up(db: Session, session_id: str, seq: int, now: datetime | None = None) -> HeldUp | None:
    """Why query `seq` of `session_id` is not coming (`jobs.stalls`), or None when nothing
    it waits for has failed (or a retry is due or under way: then it is "rendering")."""
    now = now or utcnow()
    stalls = jobs.stalls(db, session_id, seq, now)
    if not stalls:
        return None
    first = stalls[0]  # a terminal one, else the earliest retry
    what = _SOMETHING if first.kind is None else _WHAT.get(first.kind, _SOMETHING)
    if first.retry_at is None:
        return HeldUp(
            500,
            f"{what}: {first.error}; no automatic retry is left after {first.attempts} "
            f"attempts. Please tell the study's researcher (session {session_id}); once "
            "they re-run it, reload this page to go on.",
            None,
        )
    wait = max(1, math.ceil((first.retry_at - now).total_seconds()))
    return HeldUp(
        503,
        f"{what}: {first.error}; retrying at {first.retry_at:%H:%M:%S} UTC (in {wait} s)",
        wait,
    )
