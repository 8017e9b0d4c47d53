"""The operator's secret: stored salted and slow, old rows still verify, no scrypt on the
hot path; generated tokens stay SHA-256."""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server import security
from server.bootstrap import bootstrap, researcher_for_token
from server.db import transaction
from server.models import Researcher, Study
from server.security import (
    RESEARCHER_SECRETS,
    TOKEN_HASH_MAX,
    VerifiedSecrets,
    hash_secret,
    hash_token,
    is_salted,
    verify_secret,
)
from server.services.researchers import add_researcher
from server.settings import Settings
from tests.support.server import TOKEN, Workers, feedback_study

SECRET = "correct horse battery staple 2718281828"


def test_hash_secret_is_salted_slow_and_fits_the_column() -> None:
    a, b = hash_secret(SECRET), hash_secret(SECRET)
    assert a != b  # a fresh salt each time
    for stored in (a, b):
        assert is_salted(stored) and len(stored) <= TOKEN_HASH_MAX
        name, log2_n, r, p, salt, key = stored.split("$")
        assert len(security._unb64(key)) == 20
        assert (name, log2_n, r, p) == ("scrypt", "14", "8", "1")
        assert len(security._unb64(salt)) == 16
        assert SECRET not in stored and hash_token(SECRET) not in stored
        assert verify_secret(SECRET, stored)
        assert not verify_secret(SECRET + "x", stored)
        assert not verify_secret(SECRET[:-1], stored)


def test_legacy_sha256_rows_still_verify_and_junk_never_matches() -> None:
    assert verify_secret(SECRET, hashlib.sha256(SECRET.encode()).hexdigest())
    assert not verify_secret("other", hashlib.sha256(SECRET.encode()).hexdigest())
    good = hash_secret(SECRET)
    junk = [
        "",
        "scrypt$",
        "scrypt$14$8$1$salt",
        "scrypt$x$8$1$AAAA$AAAA",
        "scrypt$99$8$1$AAAA$AAAA",
        "scrypt$-1$8$1$AAAA$AAAA",
        "scrypt$14$0$1$AAAA$AAAA",
        good.rsplit("$", 1)[0] + "$!!!!",
        good[:-2],
    ]
    for stored in junk:
        assert not verify_secret(SECRET, stored), stored


def test_verified_secrets_expire_and_are_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [1000.0]
    monkeypatch.setattr(security.time, "monotonic", lambda: now[0])
    cache = VerifiedSecrets(ttl_s=60.0, max_entries=3)
    cache.remember("s1", "h1")
    assert cache.get("s1") == "h1" and cache.get("s2") is None
    now[0] += 61.0
    assert cache.get("s1") is None  # expired
    for i in range(5):
        cache.remember(f"k{i}", f"h{i}")
    assert len(cache._entries) == 3 and cache.get("k4") == "h4" and cache.get("k0") is None
    assert all(len(k) == 32 for k in cache._entries)  # keyed by a digest, not the secret
    assert not any(isinstance(k, str) for k in cache._entries)


@pytest.fixture
def scrypt_calls(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[int]]:
    """Counts scrypt runs (the real function still runs)."""
    calls: list[int] = []
    real = security._scrypt

    def counted(*a: object, **kw: object) -> bytes:
        calls.append(1)
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(security, "_scrypt", counted)
    yield calls


def test_operator_secret_is_stored_salted_and_its_requests_skip_scrypt(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    workers: Workers,
    scrypt_calls: list[int],
) -> None:
    with factory() as db:
        (stored,) = db.scalars(select(Researcher.token_hash))
    assert is_salted(stored) and verify_secret(TOKEN, stored)
    assert TOKEN not in stored and hash_token(TOKEN) != stored
    scrypt_calls.clear()  # (the check just above)

    # Start-up remembered the secret: researcher requests run no scrypt at all ...
    study = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()
    assert client.get("/api/v1/studies", headers=researcher).json()["count"] == 1
    assert scrypt_calls == []
    # ... nor does a participant's whole session (join, next, answers).
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={})
    me = {"Authorization": f"Bearer {r.json()['token']}"}
    for _ in range(2):
        workers.drain()
        q = client.get("/api/v1/session/next", headers=me).json()["query"]
        body = {"answer_id": uuid.uuid4().hex, "query_id": q["id"], "feedback": 1}
        assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201
    assert scrypt_calls == []

    # Forgotten (another process, or after the TTL): one scrypt, then remembered again.
    RESEARCHER_SECRETS.clear()
    for _ in range(3):
        assert client.get("/api/v1/studies", headers=researcher).status_code == 200
    assert len(scrypt_calls) == 1
    # A wrong secret is refused (one scrypt per salted row), and not remembered.
    wrong = {"Authorization": f"Bearer {TOKEN}x"}
    assert client.get("/api/v1/studies", headers=wrong).status_code == 401
    assert client.get("/api/v1/studies", headers=wrong).status_code == 401
    assert len(scrypt_calls) == 3


def test_deleted_operator_row_is_refused_at_once(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    assert client.get("/api/v1/studies", headers=researcher).status_code == 200
    with transaction(factory) as db:  # revoke: delete the row
        for r in db.scalars(select(Researcher)):
            db.delete(r)
    assert client.get("/api/v1/studies", headers=researcher).status_code == 401


def test_legacy_unsalted_row_is_upgraded_at_start_and_keeps_its_studies(
    settings: Settings, factory: sessionmaker[Session]
) -> None:
    secret = "an-older-deployment-secret-3141592653"
    with transaction(factory) as db:  # a row as earlier versions stored it
        legacy = Researcher(name="researcher", token_hash=hash_token(secret))
        db.add(legacy)
        db.flush()
        db.add(Study(owner_id=legacy.id, name="old", task="wipe", mode="feedback", config={}))
        legacy_id = legacy.id
    with factory() as db:  # it still verifies before any upgrade
        r = researcher_for_token(db, secret)
        assert r is not None and r.id == legacy_id
    RESEARCHER_SECRETS.clear()
    later = settings.model_copy(update={"researcher_token": secret})
    bootstrap(later, factory, demo=False)  # the next start with that secret configured
    with factory() as db:
        row = db.get(Researcher, legacy_id)
        assert row is not None and is_salted(row.token_hash)
        assert verify_secret(secret, row.token_hash)
        assert (
            db.scalar(select(Researcher).where(Researcher.token_hash == hash_token(secret))) is None
        )
        RESEARCHER_SECRETS.clear()
        found = researcher_for_token(db, secret)
        assert found is not None and found.id == legacy_id
        assert [s.name for s in db.scalars(select(Study).where(Study.owner_id == legacy_id))] == [
            "old"
        ]
    bootstrap(later, factory, demo=False)  # idempotent: still one row for that secret
    with factory() as db:
        assert sum(verify_secret(secret, h) for h in db.scalars(select(Researcher.token_hash))) == 1


def test_generated_researcher_tokens_stay_sha256_and_need_no_scrypt(
    client: TestClient, factory: sessionmaker[Session], scrypt_calls: list[int]
) -> None:
    with transaction(factory) as db:
        r, token = add_researcher(db, "lab two")
        rid = r.id
    with factory() as db:
        row = db.get(Researcher, rid)
        assert row is not None and row.token_hash == hash_token(token)
    RESEARCHER_SECRETS.clear()
    headers = {"Authorization": f"Bearer {token}"}
    assert client.get("/api/v1/studies", headers=headers).json()["count"] == 0
    assert scrypt_calls == []
