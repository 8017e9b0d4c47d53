"""Health that tells the truth, and a store that comes back by itself.

SQLite opens a database read-only, silently, when the file or its directory refuses
writes at the moment of opening (a read-only mount, a detached volume, a permission
fixed later). Such a connection stays read-only for as long as it lives, and worse, in
WAL mode every connection of the process to that file shares one shared-memory index,
opened read-only by the first of them: until every connection of the process to the
file has been closed at the same moment, even a fresh one answers "attempt to write a
readonly database". So a server started on read-only storage failed every answer, and
kept failing them after the storage was put right, until it was restarted.

What this module does about it:

- A storage refusal (read-only, I/O error, full, cannot open: `storage_refusal`) on any
  engine of the process marks the store down, closes the idle connections of every
  engine (`engine.dispose()`) and every long-lived plain connection (`ReadConnection`),
  and marks the failing connection as lost, so it is closed too.
- While the store is down, `ReadConnection`s do not reopen (their readers see "nothing
  new"), so the only connections left are the ones that writes open, and they are
  closed on each refusal: the next write after the storage came back opens the first
  connection of a clean slate and goes through. Its success marks the store up.
- `store_refusal`, the health route's probe: the rolled-back write of
  `server.db.PROBE_SQL`, again on a fresh connection when the first was refused.
"""

from __future__ import annotations

import contextlib
import logging
import sqlite3
import threading
import time
import weakref
from typing import Any

from sqlalchemy import Engine, event
from sqlalchemy.engine import ExceptionContext
from sqlalchemy.orm import Session, sessionmaker

from server.db import write_refusal

log = logging.getLogger("coachlab.health")

SQLITE_STORAGE_CODES = {8: "read-only", 10: "failing (I/O error)", 13: "full", 14: "unreachable"}
"""SQLite's primary result codes that mean the storage, not the statement, refused:
SQLITE_READONLY, SQLITE_IOERR, SQLITE_FULL, SQLITE_CANTOPEN (extended codes carry these
in their low byte)."""

WRITES = ("INSERT", "UPDATE", "DELETE")
LOG_EVERY_S = 10.0


class _Store:
    """The process's view of its storage: down since a refusal, up after a write."""

    def __init__(self) -> None:
        self.down = False
        self.generation = 0
        """Bumped on every refusal: a ReadConnection opened before it is stale."""
        self.engines: weakref.WeakSet[Engine] = weakref.WeakSet()
        self.readers: weakref.WeakSet[ReadConnection] = weakref.WeakSet()
        self.lock = threading.Lock()
        self.logged_at = 0.0


STORE = _Store()


def storage_down() -> bool:
    """Whether the last write of this process was refused by the storage (and none has
    gone through since)."""
    return STORE.down


def storage_refusal(err: BaseException | None) -> str | None:
    """What the storage refused, in words, if `err` (a DB-API error) says it did."""
    if isinstance(err, sqlite3.Error):
        code = getattr(err, "sqlite_errorcode", None)
        if code is not None:
            return SQLITE_STORAGE_CODES.get(code & 0xFF)
        message = str(err).lower()
        if "readonly" in message or "read-only" in message:
            return "read-only"
        if "unable to open" in message:
            return "unreachable"
    return None


class ReadConnection:
    """A long-lived plain sqlite3 connection for cheap reads (a worker's queue peek, the
    long-poll's readiness check), closed whenever the storage refuses a write and not
    reopened until a write has gone through again (module docstring)."""

    def __init__(self, path: str, timeout: float) -> None:
        self.path = path
        self.timeout = timeout
        self._conn: sqlite3.Connection | None = None
        self._generation = -1
        self._lock = threading.Lock()
        STORE.readers.add(self)

    def get(self) -> sqlite3.Connection | None:
        """The connection, (re)opened if needed; None while the store is down."""
        with self._lock:
            if self._conn is not None and self._generation != STORE.generation:
                self._close()
            if self._conn is None:
                if STORE.down:
                    return None
                self._generation = STORE.generation
                self._conn = sqlite3.connect(
                    self.path, timeout=self.timeout, isolation_level=None, check_same_thread=False
                )
            return self._conn

    def _close(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(sqlite3.Error):
                conn.close()

    def close(self) -> None:
        with self._lock:
            self._close()


def _mark_down(what: str) -> None:
    with STORE.lock:
        STORE.down = True
        STORE.generation += 1
        engines, readers = list(STORE.engines), list(STORE.readers)
        now = time.monotonic()
        quiet = now - STORE.logged_at < LOG_EVERY_S
        if not quiet:
            STORE.logged_at = now
    if not quiet:
        log.warning("the database storage is %s: closing its connections until a write works", what)
    for reader in readers:
        reader.close()
    for engine in engines:
        engine.dispose()  # its idle connections now; checked-out ones as they come back


@event.listens_for(Engine, "engine_connect")
def _remember_engine(conn: Any) -> None:
    STORE.engines.add(conn.engine)


@event.listens_for(Engine, "handle_error")
def invalidate_on_storage_errors(context: ExceptionContext) -> None:
    """Treat a storage refusal like a lost connection (the pool drops it) and close every
    other connection of the process to the store (module docstring)."""
    what = storage_refusal(context.original_exception)
    if what is None:
        return
    context.is_disconnect = True
    _mark_down(what)


@event.listens_for(Engine, "after_cursor_execute")
def _write_went_through(
    _conn: Any, _cursor: Any, statement: str, _params: Any, _context: Any, _many: bool
) -> None:
    if STORE.down and statement.lstrip()[:6].upper() in WRITES:
        STORE.down = False
        log.warning("the database storage takes writes again")


def _probe(factory: sessionmaker[Session]) -> str | None:
    """The rolled-back write of `server.db.write_refusal`, saying why it was refused: the
    error's name (what the logs show) and, where the storage refused, in words."""
    cause = write_refusal(factory)
    if cause is None:
        return None
    what = storage_refusal(cause)
    name = type(cause).__name__
    return f"{name}: the database storage is {what}" if what else name


def store_refusal(factory: sessionmaker[Session]) -> str | None:
    """None when the store takes a write now, else why not. A first refusal closes the
    process's connections (`invalidate_on_storage_errors`), so the second probe opens a
    fresh one: only storage that refuses that one too is reported down."""
    if _probe(factory) is None:
        return None
    return _probe(factory)
