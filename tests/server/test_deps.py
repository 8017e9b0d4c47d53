"""`run_unit`: SQLite units run inline on the loop, and in a thread when the writer is busy."""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.bootstrap import migrate
from server.db import make_engine, make_session_factory
from server.deps import run_unit
from server.models import Researcher
from server.settings import Settings


def _settings(tmp_path: Path) -> Settings:
    return Settings(
        environment="test",
        database_url=f"sqlite:///{tmp_path / 'units.db'}",
        data_dir=tmp_path / "data",
        researcher_token="unit-test-researcher-token-0123456789",
    )


def _count_in(db: Session) -> tuple[int, int]:
    n = db.scalar(select(func.count()).select_from(Researcher)) or 0
    db.commit()
    return n, threading.get_ident()


def test_unit_runs_inline_when_free_and_in_a_thread_when_the_writer_is_held(
    tmp_path: Path,
) -> None:
    settings = _settings(tmp_path)
    migrate(settings)
    engine = make_engine(settings)
    factory = make_session_factory(engine)
    holder_in, release = threading.Event(), threading.Event()

    def hold_writer() -> None:  # a transaction that ends only when told: the writer lock
        with factory() as db:
            db.scalar(select(func.count()).select_from(Researcher))
            holder_in.set()
            release.wait(10)
            db.commit()

    async def main() -> tuple[int, int, int, int]:
        loop_thread = threading.get_ident()
        with factory() as db:
            _, free = await run_unit(settings, db, _count_in)
        t = threading.Thread(target=hold_writer)
        t.start()
        assert holder_in.wait(10)
        # The holder ends only after this unit is under way: inline on the loop it would
        # block the loop forever; it must go to a thread and wait there.
        asyncio.get_running_loop().call_later(0.2, release.set)
        with factory() as db:
            _, busy = await asyncio.wait_for(run_unit(settings, db, _count_in), 10)
        t.join(10)
        return loop_thread, free, busy, int(release.is_set())

    # A loop of its own in a thread of its own: the test process's main thread may
    # already run one (Playwright's, in the browser tests of the same worker).
    out: list[tuple[int, int, int, int]] = []
    runner = threading.Thread(target=lambda: out.append(asyncio.run(main())))
    try:
        runner.start()
        runner.join(30)
    finally:
        engine.dispose()
    assert out, "the unit never completed"
    loop_thread, free, busy, released = out[0]
    assert free == loop_thread  # writer free: no thread hop
    assert busy != loop_thread and released == 1  # writer held: ran in a thread, waited


def test_the_writer_gets_another_connection_while_forty_units_wait_for_it(
    tmp_path: Path,
) -> None:
    """Units that find the writer taken wait in the threadpool holding a connection; the
    writer must still get one more (here a raw read) without waiting for the pool: an
    exhausted pool stalled 20 long-polling participants for 30 s at a time."""
    settings = _settings(tmp_path)
    migrate(settings)
    engine = make_engine(settings)
    factory = make_session_factory(engine)
    holder_in = threading.Event()
    took: list[float] = []

    def hold_writer() -> None:
        with factory() as db:
            db.scalar(select(func.count()).select_from(Researcher))
            holder_in.set()
            time.sleep(1.0)  # meanwhile the units below park in the threadpool
            t0 = time.monotonic()
            raw = engine.raw_connection()
            try:
                raw.cursor().execute("SELECT 1")
            finally:
                raw.close()
            took.append(time.monotonic() - t0)
            db.commit()

    async def main() -> list[tuple[int, int]]:
        t = threading.Thread(target=hold_writer)
        t.start()
        assert holder_in.wait(10)
        sessions = [factory() for _ in range(40)]
        try:
            return await asyncio.gather(*(run_unit(settings, db, _count_in) for db in sessions))
        finally:
            for db in sessions:
                db.close()
            t.join(60)

    counts = asyncio.run(main())
    assert len(counts) == 40 and all(n == 0 for n, _ in counts)
    assert took and took[0] < 5.0, f"the writer waited {took} s for a pool connection"
    engine.dispose()
