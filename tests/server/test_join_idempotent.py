"""Joins are idempotent by a client join key: a retried join (its reply lost) returns the
same session and token instead of a second, orphaned session."""

from __future__ import annotations

import secrets
import threading
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from server.models import Participant, StudySession
from server.services import join_keys
from tests.support.server import feedback_study


def _study(client: TestClient, researcher: dict[str, str]) -> str:
    r = client.post("/api/v1/studies", json=feedback_study(), headers=researcher)
    assert r.status_code == 201
    sid: str = r.json()["id"]
    return sid


def _sessions(factory: sessionmaker[Session], study: str) -> int:
    with factory() as db:
        n = db.scalar(select(func.count()).where(StudySession.study_id == study))
        assert n == db.scalar(select(func.count()).where(Participant.study_id == study))
        return n or 0


def test_a_retried_join_returns_the_same_session_and_token(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = _study(client, researcher)
    key = secrets.token_hex(16)
    first = client.post(f"/api/v1/studies/{study}/join", json={"join_key": key})
    assert first.status_code == 201
    again = client.post(f"/api/v1/studies/{study}/join", json={"join_key": key})
    assert again.status_code == 200, again.text
    assert again.json() == first.json()
    assert _sessions(factory, study) == 1
    me = {"Authorization": f"Bearer {again.json()['token']}"}
    assert (
        client.get("/api/v1/session", headers=me).json()["session_id"] == first.json()["session_id"]
    )
    # Another key, or none: a new session. The key is scoped to its study.
    other = client.post(f"/api/v1/studies/{study}/join", json={"join_key": secrets.token_hex(16)})
    assert other.status_code == 201 and other.json()["session_id"] != first.json()["session_id"]
    assert client.post(f"/api/v1/studies/{study}/join", json={}).status_code == 201
    elsewhere = _study(client, researcher)
    there = client.post(f"/api/v1/studies/{elsewhere}/join", json={"join_key": key})
    assert there.status_code == 201 and there.json()["token"] != first.json()["token"]
    assert _sessions(factory, study) == 3


def test_the_store_keeps_neither_key_nor_token(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = _study(client, researcher)
    key = secrets.token_urlsafe(24)
    out = client.post(f"/api/v1/studies/{study}/join", json={"join_key": key}).json()
    with factory() as db:
        rows = db.execute(text("SELECT * FROM sessions")).all()
    dump = repr(rows)
    assert key not in dump and out["token"] not in dump
    assert out["token"].encode().hex() not in dump
    with factory() as db:
        s = db.get(StudySession, out["session_id"])
        assert s is not None and s.join_key_hash == join_keys.key_hash(study, key)
        assert s.join_token_sealed is not None
        assert join_keys.unseal(study, key, s.join_token_sealed) == out["token"]
        assert join_keys.unseal(study, key + "x", s.join_token_sealed) != out["token"]


def test_a_join_key_reused_with_other_details_is_refused(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = _study(client, researcher)
    key = secrets.token_hex(16)
    body: dict[str, Any] = {"join_key": key, "external_id": "P-1"}
    assert client.post(f"/api/v1/studies/{study}/join", json=body).status_code == 201
    assert client.post(f"/api/v1/studies/{study}/join", json=body).status_code == 200
    for other in ({"join_key": key, "external_id": "P-2"}, {"join_key": key}):
        r = client.post(f"/api/v1/studies/{study}/join", json=other)
        assert r.status_code == 409 and "join key" in r.json()["detail"]
    assert _sessions(factory, study) == 1


def test_a_join_key_must_be_long_and_plain(client: TestClient, researcher: dict[str, str]) -> None:
    study = _study(client, researcher)
    for bad in ("short", "x" * 65, "a" * 30 + " b", 12345678901234567890123):
        r = client.post(f"/api/v1/studies/{study}/join", json={"join_key": bad})
        assert r.status_code == 422, bad


def test_concurrent_joins_with_one_key_make_one_session(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = _study(client, researcher)
    key = secrets.token_hex(16)
    codes: list[int] = []
    tokens: set[str] = set()
    go = threading.Barrier(4)

    def join() -> None:
        go.wait()
        r = client.post(f"/api/v1/studies/{study}/join", json={"join_key": key})
        if r.status_code == 409:  # lost a race on the unique index: the retry replays
            r = client.post(f"/api/v1/studies/{study}/join", json={"join_key": key})
        codes.append(r.status_code)
        tokens.add(r.json()["token"])

    threads = [threading.Thread(target=join) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes) == [200, 200, 200, 201] and len(tokens) == 1
    assert _sessions(factory, study) == 1
