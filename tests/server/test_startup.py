"""Servers started at once on one fresh database: migrations and bootstrap take a lock,
so every start succeeds, the schema is at head, and there is one operator row."""

from __future__ import annotations

import multiprocessing
import subprocess
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, func, select

from server.bootstrap import alembic_config, bootstrap, migrate
from server.db import make_engine, make_session_factory
from server.models import Researcher, Study
from server.security import verify_secret
from server.settings import Settings
from tests.support.harness import free_port, serve_argv, serve_env, stop_process, wait_healthy
from tests.support.server import TOKEN, pg_database

STARTS = 3
"""Processes starting at once in each round."""
ROUNDS = 4


def _start(settings: Settings, go: Any, demo: bool) -> None:
    """What `coachlab serve` does to the store before it serves: migrate, bootstrap."""
    try:
        go.wait(30)
        migrate(settings)
        engine = make_engine(settings)
        bootstrap(settings, make_session_factory(engine), demo=demo)
        engine.dispose()
    except BaseException:
        traceback.print_exc()
        raise


def _start_at_once(settings: Settings, demo: bool) -> list[int | None]:
    """Exit codes of STARTS forked processes released together by a barrier."""
    ctx = multiprocessing.get_context("fork")  # everything imported already: no start-up lag
    go = ctx.Barrier(STARTS)
    procs = [ctx.Process(target=_start, args=(settings, go, demo)) for _ in range(STARTS)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        if p.is_alive():
            p.kill()
            p.join()
    return [p.exitcode for p in procs]


def _check_at_head_with_one_operator(settings: Settings, demo: bool) -> None:
    head = ScriptDirectory.from_config(alembic_config(settings)).get_current_head()
    engine = create_engine(settings.database_url)
    with engine.connect() as conn:
        assert MigrationContext.configure(conn).get_current_heads() == (head,)
    factory = make_session_factory(engine)
    with factory() as db:
        hashes = list(db.scalars(select(Researcher.token_hash)))
        assert sum(verify_secret(TOKEN, h) for h in hashes) == 1, "one operator row"
        demos = db.scalar(select(func.count()).select_from(Study).where(Study.is_demo)) or 0
    engine.dispose()
    if demo:
        assert demos == 2  # the demo studies once (wipe and push), not once per start
    else:
        assert demos == 0


def _settings(url: str, tmp_path: Path) -> Settings:
    return Settings(
        environment="test", database_url=url, data_dir=tmp_path / "data", researcher_token=TOKEN
    )


@pytest.fixture
def fresh_pg(request: pytest.FixtureRequest) -> Iterator[Any]:
    srv = request.getfixturevalue("pg_server")

    def make() -> Iterator[str]:
        return pg_database(srv)

    yield make


def test_concurrent_starts_on_a_fresh_postgres_database(fresh_pg: Any, tmp_path: Path) -> None:
    for n in range(ROUNDS):
        dbs = fresh_pg()
        url = next(dbs)
        try:
            settings = _settings(url, tmp_path)
            codes = _start_at_once(settings, demo=n % 2 == 0)
            assert codes == [0] * STARTS, f"round {n}: exit codes {codes}"
            _check_at_head_with_one_operator(settings, demo=n % 2 == 0)
        finally:
            next(dbs, None)  # drop the database


def test_concurrent_starts_on_a_fresh_sqlite_file(tmp_path: Path) -> None:
    for n in range(ROUNDS):
        settings = _settings(f"sqlite:///{tmp_path / f'r{n}' / 'coachlab.db'}", tmp_path)
        codes = _start_at_once(settings, demo=n % 2 == 0)
        assert codes == [0] * STARTS, f"round {n}: exit codes {codes}"
        _check_at_head_with_one_operator(settings, demo=n % 2 == 0)


def test_two_serve_processes_at_once_on_a_fresh_postgres_database(
    fresh_pg: Any, tmp_path: Path
) -> None:
    """Two real `coachlab serve` started together on one fresh database both come up
    healthy and share one operator (the race the lock removes ended one of them)."""
    dbs = fresh_pg()
    url = next(dbs)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        started = []
        for i in range(2):
            root = tmp_path / f"server{i}"
            root.mkdir()
            port, log = free_port(), root / "serve.log"
            env = serve_env(root, TOKEN, database_url=url)
            argv = serve_argv(port, "--no-workers", "--no-pretrain")
            with log.open("wb") as out:
                procs.append(subprocess.Popen(argv, env=env, stdout=out, stderr=out))
            started.append((f"http://127.0.0.1:{port}", procs[-1], log))
        for base, proc, log in started:
            wait_healthy(base, proc, log, timeout_s=90)
            r = httpx.get(f"{base}/api/v1/studies", headers={"Authorization": f"Bearer {TOKEN}"})
            assert r.status_code == 200, r.text
        _check_at_head_with_one_operator(_settings(url, tmp_path), demo=True)
    finally:
        for proc in procs:
            stop_process(proc)
        next(dbs, None)  # drop the database
