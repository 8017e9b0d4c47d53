"""SQLite commits are durable by default: every connection runs synchronous=FULL."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import text

from server.db import make_engine
from server.settings import Settings
from tests.support.server import TOKEN

FULL, NORMAL = 2, 1  # what PRAGMA synchronous reports


def _settings(tmp_path: Path, **over: str) -> Settings:
    return Settings(
        environment="test",
        database_url=f"sqlite:///{tmp_path / 'coachlab.db'}",
        researcher_token=TOKEN,
        _env_file=None,  # type: ignore[call-arg]
        **over,  # type: ignore[arg-type]
    )


def test_every_new_sqlite_connection_is_synchronous_full(tmp_path: Path) -> None:
    engine = make_engine(_settings(tmp_path))
    try:
        # Three connections open at once, so each is new (the pool's connect hook ran);
        # asked at the driver level, outside a transaction (each would BEGIN IMMEDIATE).
        conns = [engine.raw_connection() for _ in range(3)]
        for conn in conns:
            assert conn.driver_connection is not None
            assert conn.driver_connection.execute("PRAGMA synchronous").fetchone() == (FULL,)
            assert conn.driver_connection.execute("PRAGMA journal_mode").fetchone() == ("wal",)
        for conn in conns:
            conn.close()
        with engine.begin() as tx:  # and through a transaction of the engine
            assert tx.execute(text("PRAGMA synchronous")).scalar() == FULL
    finally:
        engine.dispose()


def test_normal_only_when_asked_for(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COACHLAB_SQLITE_SYNCHRONOUS", "NORMAL")
    engine = make_engine(_settings(tmp_path))
    try:
        with engine.connect() as conn:
            assert conn.execute(text("PRAGMA synchronous")).scalar() == NORMAL
    finally:
        engine.dispose()
    monkeypatch.setenv("COACHLAB_SQLITE_SYNCHRONOUS", "OFF")
    with pytest.raises(ValueError, match="sqlite_synchronous"):
        _settings(tmp_path)
