"""Long-poll for GET next: hold a request until its query is ready, without busy polling.

Queries turn ready in the render workers (other processes), so the API cannot be told;
instead one poller per app checks, every `poll_s`, all the (session, seq) pairs that
requests are waiting for in ONE small read, and wakes those whose query is ready. A
waiting request holds no database transaction and no threadpool thread, so a few
hundred of them cost one query per `poll_s`, where clients that poll cost a request
each (auth, a transaction, JSON) every few tens of milliseconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import sqlite3

from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select, tuple_
from sqlalchemy.orm import Session, sessionmaker

from server.models import Query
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
        self._conn: sqlite3.Connection | None = None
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
        if self._conn is None:
            self._conn = sqlite3.connect(
                self.sqlite_path, timeout=5.0, isolation_level=None, check_same_thread=False
            )
        sessions = sorted({s for s, _ in keys})
        marks = ",".join("?" * len(sessions))
        rows = self._conn.execute(
            f"SELECT session_id, seq FROM queries WHERE status = ? AND session_id IN ({marks})",
            [QueryStatus.READY, *sessions],
        ).fetchall()
        return {(str(s), int(q)) for s, q in rows} & set(keys)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
