"""Migration 0003 on a store with jobs in it: a job that failed for good before it gets one
more round (a store that met a passing fault heals on upgrade); join keys are unique
within a study; down and up again."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import pytest
from alembic import command
from sqlalchemy import Connection, CursorResult, create_engine, text
from sqlalchemy.exc import IntegrityError

from server.bootstrap import alembic_config, migrate
from server.db import make_engine, make_session_factory, transaction
from server.services import jobs
from server.settings import Settings

NOW = datetime(2026, 12, 1, 10, tzinfo=UTC)


def _run(conn: Connection, sql: str, **params: Any) -> CursorResult[Any]:
    return conn.execute(text(sql), {"now": NOW, **params})


def _session(conn: Connection, sid: str) -> None:
    _run(conn, "INSERT INTO participants (id, study_id, created_at) VALUES (:s, 'st', :now)", s=sid)
    _run(
        conn,
        "INSERT INTO sessions (id, study_id, participant_id, token_hash, status, seed, "
        "controller, state, answered, created_at) VALUES (:s, 'st', :s, :s, 'active', 1, "
        "'expert', '{}', 0, :now)",
        s=sid,
    )


def test_jobs_failed_before_0003_get_one_more_round(settings: Settings) -> None:
    command.upgrade(alembic_config(settings), "0002")
    engine = create_engine(settings.database_url)
    with engine.begin() as conn:
        _run(
            conn,
            "INSERT INTO researchers (id, name, token_hash, created_at) "
            "VALUES ('r', 'r', 'h', :now)",
        )
        _run(
            conn,
            "INSERT INTO studies (id, owner_id, name, task, mode, config, is_demo, "
            "created_at) VALUES ('st', 'r', 'n', 'wipe', 'feedback', '{}', false, :now)",
        )
        _session(conn, "s1")
        for key, status in (("pref:q1:0", "failed"), ("pref:q1:1", "done")):
            _run(
                conn,
                "INSERT INTO jobs (kind, session_id, dedupe_key, status, payload, attempts, "
                "error, created_at) VALUES ('probe', 's1', :k, :st, '{}', 3, 'OSError', :now)",
                k=key,
                st=status,
            )
    engine.dispose()

    migrate(settings)

    engine = make_engine(settings)
    factory = make_session_factory(engine)
    with engine.connect() as conn:
        got = dict(
            tuple(r) for r in _run(conn, "SELECT dedupe_key, retry_at FROM jobs ORDER BY id")
        )
    assert got["pref:q1:0"] is not None and got["pref:q1:1"] is None
    with transaction(factory) as db:
        job = jobs.claim(db, "probe", "w", 60.0)
        assert job is not None and job.dedupe_key == "pref:q1:0" and job.attempts == 4
        assert jobs.claim(db, "probe", "w", 60.0) is None
    with engine.begin() as conn:  # join keys: NULL for many, a key once per study
        _session(conn, "s2")
        _run(conn, "UPDATE sessions SET join_key_hash = 'k' WHERE id = 's1'")
    with pytest.raises(IntegrityError), engine.begin() as conn:
        _run(conn, "UPDATE sessions SET join_key_hash = 'k' WHERE id = 's2'")
    engine.dispose()


def test_0003_downgrades_and_upgrades_again(settings: Settings) -> None:
    migrate(settings)
    cfg = alembic_config(settings)
    command.downgrade(cfg, "0002")
    command.upgrade(cfg, "0003_retry_join")
    migrate(settings)
