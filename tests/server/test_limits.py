"""Abuse limits of public links, on SQLite and PostgreSQL: join rates per client address
and in all (429 with Retry-After; a refused join stores nothing and renders nothing) and a
study's capacity ('study is full')."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.models import Job, Participant, StudySession
from server.services.limits import TokenBucket
from server.settings import Settings
from tests.support.server import feedback_study


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def test_a_bucket_allows_its_burst_then_its_rate() -> None:
    clock = Clock()
    bucket = TokenBucket(burst=3, per_minute=6, clock=clock)  # a token every 10 s
    for _ in range(3):
        assert bucket.wait_s("a", clock()) == 0
        bucket.take("a", clock())
    assert bucket.wait_s("a", clock()) == pytest.approx(10.0)
    assert bucket.wait_s("b", clock()) == 0  # another key has its own burst
    clock.t += 4
    assert bucket.wait_s("a", clock()) == pytest.approx(6.0)
    clock.t += 6
    assert bucket.wait_s("a", clock()) == 0


def test_a_bucket_forgets_keys_that_refilled() -> None:
    clock = Clock()
    bucket = TokenBucket(burst=2, per_minute=60, max_keys=3, clock=clock)
    for key in "abc":
        bucket.take(key, clock())
    clock.t += 5  # every bucket is full again: nothing to remember
    bucket.take("d", clock())
    assert set(bucket._buckets) == {"d"}


def _counts(factory: sessionmaker[Session]) -> tuple[int, int, int]:
    with factory() as db:
        return (
            db.scalar(select(func.count()).select_from(StudySession)) or 0,
            db.scalar(select(func.count()).select_from(Participant)) or 0,
            db.scalar(select(func.count()).select_from(Job)) or 0,
        )


@pytest.fixture
def limited(settings: Settings, factory: sessionmaker[Session]) -> Iterator[TestClient]:
    """The app with 2 joins per address and 3 in all (then 1 a minute)."""
    tight = settings.model_copy(
        update={
            "join_burst_per_address": 2,
            "join_per_minute_per_address": 1.0,
            "join_burst_global": 3,
            "join_per_minute_global": 1.0,
        }
    )
    with TestClient(create_app(tight, factory), client=("203.0.113.7", 4000)) as c:
        yield c


def test_a_limited_join_gets_429_and_creates_nothing(
    limited: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = limited.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()["id"]
    url = f"/api/v1/studies/{study}/join"
    assert [limited.post(url, json={}).status_code for _ in range(2)] == [201, 201]
    before = _counts(factory)
    assert before[0] == 2 and before[2] > 0  # the admitted joins enqueued their work
    r = limited.post(url, json={})
    assert r.status_code == 429
    assert "too many joins from your address" in r.json()["detail"]
    assert 1 <= int(r.headers["Retry-After"]) <= 60
    assert _counts(factory) == before  # no session, no participant, no render job
    # Another address still joins, until the server's own limit is reached.
    other = TestClient(limited.app, client=("198.51.100.9", 4000))
    assert other.post(url, json={}).status_code == 201
    r = other.post(url, json={})
    assert r.status_code == 429 and "to this server" in r.json()["detail"]
    r = other.post(f"/api/v1/studies/{study}/decline", json={})
    assert r.status_code == 429  # declining records a row too: the same limit
    assert _counts(factory)[0] == 3


def test_a_full_study_says_so(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    total = feedback_study(limits={"max_sessions": 2})
    study = client.post("/api/v1/studies", json=total, headers=researcher).json()["id"]
    url = f"/api/v1/studies/{study}/join"
    assert [client.post(url, json={}).status_code for _ in range(2)] == [201, 201]
    r = client.post(url, json={})
    assert r.status_code == 403 and "study is full" in r.json()["detail"]
    at_once = feedback_study(limits={"max_concurrent": 1})
    study = client.post("/api/v1/studies", json=at_once, headers=researcher).json()["id"]
    url = f"/api/v1/studies/{study}/join"
    first = client.post(url, json={})
    assert first.status_code == 201
    r = client.post(url, json={})
    assert r.status_code == 409 and "study is full right now" in r.json()["detail"]
    assert r.headers["Retry-After"] == "60"
    with factory() as db:  # the active session ends: its place is free again
        s = db.get(StudySession, first.json()["session_id"])
        assert s is not None
        s.status = "complete"
        db.commit()
    second = client.post(url, json={})
    assert second.status_code == 201
    assert client.post(url, json={}).status_code == 409
    with factory() as db:  # the session holding the place goes quiet for over an hour
        s = db.get(StudySession, second.json()["session_id"])
        assert s is not None
        s.created_at = s.created_at - timedelta(minutes=61)
        db.commit()
    assert client.post(url, json={}).status_code == 201
    for bad in (
        {"max_sessions": 0},
        {"max_concurrent": -1},
        {"max_sessions": "x"},
        {"idle_minutes": 0},
    ):
        r = client.post("/api/v1/studies", json=feedback_study(limits=bad), headers=researcher)
        assert r.status_code == 422, bad
