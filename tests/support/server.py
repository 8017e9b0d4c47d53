"""Server fixtures: a fresh database per test, migrated; the app in a TestClient; workers
run inline. `tests/server/conftest.py` and `tests/system/conftest.py` load them.

Every test that uses the `settings` fixture (and so `factory`, `client`, `workers`)
runs twice: on a fresh SQLite file and on a fresh database of a real PostgreSQL 15
server, one server per test session (per xdist worker). The PostgreSQL half is
skipped only when PostgreSQL is not installed and CI is unset.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from httpx import Response
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.bootstrap import bootstrap, migrate
from server.db import make_engine, make_session_factory
from server.settings import Settings
from server.workers.runner import Worker
from tests.support.postgres import PostgresServer, find_pg_bin

TOKEN = "test-researcher-token-0123456789"
BACKENDS = ("sqlite", "postgres")


@pytest.fixture(scope="session")
def pg_server() -> Iterator[PostgresServer]:
    """One throwaway PostgreSQL server for the whole test session."""
    if find_pg_bin() is None:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL is not installed (CI must run the PostgreSQL half)")
        pytest.skip("PostgreSQL is not installed (CI unset): SQLite only")
    srv = PostgresServer().start()
    yield srv
    srv.stop()


def pg_database(srv: PostgresServer) -> Iterator[str]:
    """A fresh database on `srv` (dropped afterwards, connections and all); yields its URL."""
    import psycopg

    name = f"t_{uuid.uuid4().hex[:16]}"
    admin = f"host=127.0.0.1 port={srv.port} user=postgres dbname=postgres"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    yield srv.url.rsplit("/", 1)[0] + f"/{name}"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'coachlab.db'}"
        return
    yield from pg_database(request.getfixturevalue("pg_server"))


def make_settings(root: Path, database_url: str) -> Settings:
    """Test settings with the data and models under `root`."""
    return Settings(
        environment="test",
        database_url=database_url,
        data_dir=root / "data",
        models_dir=root / "models",
        researcher_token=TOKEN,
    )


@pytest.fixture
def settings(tmp_path: Path, database_url: str) -> Settings:
    return make_settings(tmp_path, database_url)


@pytest.fixture
def factory(settings: Settings) -> Iterator[sessionmaker[Session]]:
    migrate(settings)
    engine = make_engine(settings)
    f = make_session_factory(engine)
    bootstrap(settings, f, demo=False)
    yield f
    engine.dispose()


@pytest.fixture
def client(settings: Settings, factory: sessionmaker[Session]) -> Iterator[TestClient]:
    with TestClient(create_app(settings, factory)) as c:
        yield c


@pytest.fixture
def researcher() -> dict[str, str]:
    return {"Authorization": f"Bearer {TOKEN}"}


class Workers:
    """One worker of each kind, pumped by the test until no job is left."""

    def __init__(self, settings: Settings, factory: sessionmaker[Session]) -> None:
        self.workers = [Worker(k, settings, factory) for k in ("coach", "sysid", "render")]
        for w in self.workers:
            w._setup()

    def drain(self, limit: int = 200) -> int:
        n = 0
        while n < limit:
            busy = [w.run_once() for w in self.workers]
            if not any(busy):
                return n
            n += 1
        raise AssertionError("workers did not go idle")


@pytest.fixture
def workers(settings: Settings, factory: sessionmaker[Session]) -> Workers:
    return Workers(settings, factory)


def join(client: TestClient, study_id: str) -> dict[str, str]:
    """Join `study_id` as a new participant: their Authorization headers."""
    r = client.post(f"/api/v1/studies/{study_id}/join", json={})
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}


def ready_query(client: TestClient, me: dict[str, str]) -> dict[str, Any]:
    """Participant `me`'s next query, which must be ready now."""
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200 and r.json()["status"] == "ready", r.text
    q: dict[str, Any] = r.json()["query"]
    return q


def next_query(client: TestClient, me: dict[str, str], workers: Workers) -> dict[str, Any]:
    """Participant `me`'s next query once the workers have nothing left to do."""
    workers.drain()
    return ready_query(client, me)


def next_when_ready(client: TestClient, me: dict[str, str], workers: Workers) -> dict[str, Any]:
    """GET next (the whole reply: a query, or complete) once it is not rendering, pumping
    the workers between tries."""
    for _ in range(50):
        workers.drain()
        nxt: dict[str, Any] = client.get("/api/v1/session/next", headers=me).json()
        if nxt["status"] != "rendering":
            return nxt
    raise AssertionError("the next query never became ready")


def post_answer(client: TestClient, me: dict[str, str], query_id: str, **answer: Any) -> Response:
    """POST participant `me`'s answer `answer` to `query_id`, under a fresh answer id."""
    body = {"answer_id": uuid.uuid4().hex, "query_id": query_id, **answer}
    return client.post("/api/v1/session/answers", headers=me, json=body)


def feedback_study(**over: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "fb",
        "task": "wipe",
        "mode": "feedback",
        "grid_rows": 2,
        "grid_cols": 2,
        "episode_steps": 4,
        "budget": 3,
        "coach_alpha": 1.0,
    }
    return {**body, **over}


def preference_study(**over: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "pref",
        "task": "wipe",
        "mode": "preference",
        "budget": 2,
        "clip_ticks": 10,
        "true_phi": {"kind": "fixed", "value": 0.84},
        "sampling": "uniform",
    }
    return {**body, **over}
