"""Engine and sessions: SQLite in WAL mode with writer-serialising transactions, or PostgreSQL.

SQLite transactions start with BEGIN IMMEDIATE, so a read-then-write transaction
(claiming a job, promoting a query) never fails on a stale snapshot: writers queue
on the busy timeout instead. PostgreSQL uses row locks (FOR UPDATE SKIP LOCKED).
SQLite runs with synchronous=FULL by default (`Settings.sqlite_synchronous`): a commit,
and so an acknowledged answer, is on disk before it is reported, power loss included.
"""

from __future__ import annotations

import asyncio
import logging
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event, text
from sqlalchemy.exc import DBAPIError, SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from server.settings import Settings

log = logging.getLogger("coachlab.db")


class WriterBusy(RuntimeError):
    """A transaction was begun on the event loop while another holds SQLite's writer
    lock: nothing was done; the caller reruns its unit of work in a thread."""


def _on_event_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


def sqlite_path(url: str) -> Path | None:
    """The database file of a `sqlite:///` URL (None for in-memory or other backends),
    also of a URI filename (`sqlite:///file:PATH?mode=ro&uri=true`)."""
    prefix = "sqlite:///"
    if not url.startswith(prefix):
        return None
    name = url[len(prefix) :]
    if name.startswith("file:"):
        name = name[len("file:") :].partition("?")[0]
    if name in ("", ":memory:"):
        return None
    return Path(name)


def _use_wal(cur: Any, wait_s: float = 30.0) -> None:
    """Put the database in WAL mode (persistent: a no-op once it is). Switching needs the
    file to itself and SQLite answers "database is locked" at once, without its busy
    handler, while another process opens the fresh file (servers starting together):
    retry for up to `wait_s`."""
    if str(cur.execute("PRAGMA journal_mode").fetchone()[0]).lower() == "wal":
        return
    deadline = time.monotonic() + wait_s
    while True:
        try:
            cur.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError as err:
            if "locked" not in str(err) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


SQLITE_POOL_SIZE = 8
SQLITE_POOL_OVERFLOW = 72
"""SQLite connections kept open / opened beyond them: together above the threadpool's 40
threads plus the in-process workers' (`make_engine`)."""


def make_engine(settings: Settings) -> Engine:
    url = settings.database_url
    if not settings.is_sqlite:
        return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)
    path = sqlite_path(url)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
    # Room for every thread that can hold a connection at once: units that found the
    # writer lock taken wait for it in the threadpool (anyio's 40 threads) holding their
    # connection, and a unit on the event loop that then needs one must never wait for
    # the pool: it would block the loop while holding the writer lock they wait on (a
    # 30 s stall per pool timeout under 20 long-polling participants). A SQLite
    # connection is a file handle, so the cap costs nothing until it is used.
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": 30},
        pool_size=SQLITE_POOL_SIZE,
        max_overflow=SQLITE_POOL_OVERFLOW,
    )
    synchronous = {"FULL": "FULL", "NORMAL": "NORMAL"}[settings.sqlite_synchronous]

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # let SQLAlchemy's "begin" event issue BEGIN
        cur = dbapi_conn.cursor()
        _use_wal(cur)
        cur.execute(f"PRAGMA synchronous={synchronous}")  # FULL: acknowledged = durable
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.close()

    # Writers of this process queue on a lock instead of on SQLite's busy handler, whose
    # growing sleeps (up to 100 ms a try) starve unlucky threads: p99 of an answer post
    # drops from seconds to milliseconds under load. Other processes still use the handler.
    writer = threading.Lock()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        if _on_event_loop():
            # A unit run inline on the loop (`server.deps.run_unit`) never waits here: the
            # holder may be a transaction whose end is itself waiting for the loop.
            if not writer.acquire(blocking=False):
                raise WriterBusy("the store's writer lock is held; run this in a thread")
            held = True
        else:
            held = writer.acquire(timeout=30.0)  # past that, fall back on the busy handler
        conn.info["coachlab_writer"] = held
        try:
            conn.exec_driver_sql("BEGIN IMMEDIATE")
        except BaseException:
            _release(conn)
            raise

    def _release(conn: Any) -> None:
        if not conn.invalidated and conn.info.pop("coachlab_writer", False):
            writer.release()  # (an invalidated connection's lock goes back via _reclaim)

    def _end(sql: str) -> Any:
        def _finish(conn: Any) -> None:
            # End the transaction here, then let the next writer in (SQLAlchemy's own
            # commit()/rollback() that follows is a no-op on an idle sqlite3 connection).
            if conn.invalidated:
                return
            try:
                dbapi = conn.connection.driver_connection
                if dbapi.in_transaction:
                    dbapi.execute(sql)
            finally:
                _release(conn)

        return _finish

    event.listen(engine, "commit", _end("COMMIT"))
    event.listen(engine, "rollback", _end("ROLLBACK"))

    def _reclaim(_dbapi_conn: Any, record: Any, *_: Any) -> None:
        # Safety net: a connection back in the pool (or dropped) never keeps the lock.
        if record is not None and record.info.pop("coachlab_writer", False):
            writer.release()

    for name in ("checkin", "invalidate", "close"):
        event.listen(engine, name, _reclaim)

    return engine


SCHEMA_LOCK_KEY = int.from_bytes(b"coachlab", "big")
"""PostgreSQL advisory lock key (a fixed bigint) held while migrating and bootstrapping."""


def lock_schema(conn: Connection | Session) -> None:
    """Serialise start-up work (migrations, the operator's researcher row, demo studies)
    between processes on one database, until the current transaction ends (begun here
    if none is open).

    PostgreSQL: `pg_advisory_xact_lock` on a fixed key; a second process waits here
    until the first commits, then sees its work. SQLite: every transaction of
    `make_engine`'s engines starts with BEGIN IMMEDIATE, which already admits one writer
    per database file, so executing any statement serialises."""
    bind = conn.get_bind() if isinstance(conn, Session) else conn
    if bind.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": SCHEMA_LOCK_KEY})
    elif bind.dialect.name == "sqlite":
        conn.execute(text("SELECT 1"))  # begins the transaction: BEGIN IMMEDIATE


PROBE_SQL = "UPDATE alembic_version SET version_num = version_num"
"""The health probe's write: the one alembic_version row set to itself, then rolled back."""


def write_refusal(factory: sessionmaker[Session]) -> BaseException | None:
    """None if the store accepts a write now, else the error it refused one with (the
    driver's, where there is one). Nothing changes: the probe rolls back. On SQLite it
    takes the writer lock (BEGIN IMMEDIATE) and writes a page, so a read-only file,
    directory, mount or connection (`mode=ro`, `query_only`) fails it; on PostgreSQL a
    read-only transaction or a standby does. Cheap: no fsync, one row lock held for a
    moment."""
    try:
        with factory() as db:
            try:
                db.execute(text(PROBE_SQL))
            finally:
                db.rollback()
    except SQLAlchemyError as exc:
        log.warning("store write probe failed: %s", exc)
        return exc.orig if isinstance(exc, DBAPIError) and exc.orig is not None else exc
    return None


def write_probe(factory: sessionmaker[Session]) -> str | None:
    """None if the store accepts a write now, else the name of the error it refused one
    with (`write_refusal`)."""
    cause = write_refusal(factory)
    return None if cause is None else type(cause).__name__


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


@contextmanager
def transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """One unit of work: commit on success, roll back on any exception."""
    with factory() as db, db.begin():
        yield db
