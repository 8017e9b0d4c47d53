"""GET /api/v1/health probes a write: 503 with the reason when the store is read-only."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.db import make_engine, make_session_factory, sqlite_path
from server.models import Study
from server.settings import Settings
from tests.support.server import feedback_study


def test_healthy_store_answers_200_and_the_probe_changes_nothing(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    client.post("/api/v1/studies", json=feedback_study(), headers=researcher)
    with factory() as db:
        before = db.scalar(select(func.count()).select_from(Study))
    for _ in range(3):
        r = client.get("/api/v1/health")
        assert r.status_code == 200 and r.json()["status"] == "ok"
    with factory() as db:
        assert db.scalar(select(func.count()).select_from(Study)) == before


@pytest.fixture
def read_only_client(
    settings: Settings, factory: sessionmaker[Session]
) -> Iterator[tuple[TestClient, sessionmaker[Session]]]:
    """The app on a migrated, bootstrapped store whose every connection refuses writes at
    the database itself: SQLite's `query_only`, PostgreSQL's read-only transactions (as
    a read-only file or mount, or a standby, would)."""
    engine = make_engine(settings)

    @event.listens_for(engine, "connect")
    def _read_only(dbapi_conn: Any, _record: Any) -> None:
        if settings.is_sqlite:
            dbapi_conn.execute("PRAGMA query_only=ON")
        else:
            dbapi_conn.execute("SET default_transaction_read_only = on")
            dbapi_conn.commit()

    ro = make_session_factory(engine)
    with TestClient(create_app(settings, ro)) as c:
        yield c, ro
    engine.dispose()


def test_read_only_store_is_unhealthy(
    read_only_client: tuple[TestClient, sessionmaker[Session]],
    researcher: dict[str, str],
    settings: Settings,
) -> None:
    client, _ = read_only_client
    if not settings.is_sqlite:  # (SQLite: query_only refuses even BEGIN IMMEDIATE)
        assert client.get("/api/v1/studies", headers=researcher).status_code == 200
    r = client.get("/api/v1/health")
    assert r.status_code == 503, r.text
    detail = r.json()["detail"]
    assert "refused a write" in detail and "answers would fail" in detail
    # ... and indeed a write through it fails, which is what the 503 warns of.
    with pytest.raises(Exception, match="read"):
        client.post("/api/v1/studies", json=feedback_study(), headers=researcher)


def test_sqlite_file_opened_read_only_is_unhealthy(
    settings: Settings, factory: sessionmaker[Session], researcher: dict[str, str]
) -> None:
    """The file itself read-only (`mode=ro`: what a chmod or a read-only mount does to a
    non-root server). BEGIN IMMEDIATE still succeeds there; only a real write fails."""
    path = sqlite_path(settings.database_url)
    if path is None:
        pytest.skip("SQLite only")
    ro = settings.model_copy(update={"database_url": f"sqlite:///file:{path}?mode=ro&uri=true"})
    assert sqlite_path(ro.database_url) == path
    with TestClient(create_app(ro)) as client:
        assert client.get("/api/v1/studies", headers=researcher).status_code == 200
        r = client.get("/api/v1/health")
        assert r.status_code == 503 and "OperationalError" in r.json()["detail"], r.text
        body = {"answer_id": uuid.uuid4().hex, "query_id": "x", "feedback": 1}
        assert client.post("/api/v1/session/answers", json=body).status_code == 401
    with TestClient(create_app(settings, factory)) as client:  # the same file, writable
        assert client.get("/api/v1/health").status_code == 200


def test_health_503_is_documented(client: TestClient) -> None:
    op = client.get("/openapi.json").json()["paths"]["/api/v1/health"]["get"]
    assert {"200", "503"} <= set(op["responses"])
