"""Migration 0002 on a store with answers in it: answer ids become unique per session."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import pytest
from alembic import command
from sqlalchemy import Connection, CursorResult, create_engine, text
from sqlalchemy.exc import IntegrityError

from server.bootstrap import alembic_config, migrate
from server.settings import Settings

NOW = datetime(2026, 12, 1, 10, tzinfo=UTC)


def _run(conn: Connection, sql: str, **params: Any) -> CursorResult[Any]:
    return conn.execute(text(sql), {"now": NOW, **params})


def _rows(conn: Connection, session: str, query: str, answer: str, shown_sql: str) -> None:
    """A session with one answered query (shown at `shown_sql`, an SQL expression) and the
    model version its update made."""
    _run(
        conn,
        "INSERT INTO participants (id, study_id, created_at) VALUES (:s, 'st', :now)",
        s=session,
    )
    _run(
        conn,
        "INSERT INTO sessions (id, study_id, participant_id, token_hash, status, seed, "
        "controller, state, answered, created_at) VALUES (:s, 'st', :s, :s, 'active', 1, "
        "'expert', '{}', 1, :now)",
        s=session,
    )
    _run(
        conn,
        "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, truth, "
        "created_at) VALUES (:q, :s, 0, 0, 'feedback', 'answered', '{}', '{}', :now)",
        q=query,
        s=session,
    )
    _run(
        conn,
        "INSERT INTO answers (id, query_id, session_id, kind, feedback, shown_at, "
        f"received_at) VALUES (:a, :q, :s, 'feedback', 1, {shown_sql}, :now)",
        a=answer,
        q=query,
        s=session,
    )
    _run(
        conn,
        "INSERT INTO model_versions (session_id, kind, number, answer_id, params, "
        "created_at) VALUES (:s, 'coach', 1, :a, '{}', :now)",
        s=session,
        a=answer,
    )


def test_answer_ids_become_unique_per_session(settings: Settings) -> None:
    command.upgrade(alembic_config(settings), "0001")
    engine = create_engine(settings.database_url)
    pg = engine.dialect.name == "postgresql"
    # A client time PostgreSQL kept in 1 BC (0001-01-01T00:00:00+14:00): no reader can load it.
    bc = "TIMESTAMPTZ '0001-12-31 10:00:00+00 BC'" if pg else "'0001-01-01 00:00:00'"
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
        _rows(conn, "s1", "q1", "answer-one", bc)
        _rows(conn, "s2", "q2", "answer-two", ":now")
    engine.dispose()

    migrate(settings)  # to head, through 0002, with rows that refer to the answers

    engine = create_engine(settings.database_url)
    with engine.begin() as conn:
        got = [
            tuple(r) for r in _run(conn, "SELECT id, client_id, shown_at FROM answers ORDER BY id")
        ]
        assert [(r[0], r[1]) for r in got] == [
            ("answer-one", "answer-one"),
            ("answer-two", "answer-two"),
        ]
        if pg:  # the 1 BC time is cleared, the other kept
            assert got[0][2] is None and got[1][2] is not None
        # Another session may now use an id that s1 used ...
        _run(
            conn,
            "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, "
            "truth, created_at) VALUES ('q3', 's2', 1, 0, 'feedback', 'answered', '{}', "
            "'{}', :now)",
        )
        _run(
            conn,
            "INSERT INTO answers (id, client_id, query_id, session_id, kind, feedback, "
            "received_at) VALUES ('fresh-row-key', 'answer-one', 'q3', 's2', 'feedback', "
            "0, :now)",
        )
    # ... but one session may not use it twice.
    with pytest.raises(IntegrityError), engine.begin() as conn:
        _run(
            conn,
            "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, "
            "truth, created_at) VALUES ('q4', 's2', 2, 0, 'feedback', 'answered', '{}', "
            "'{}', :now)",
        )
        _run(
            conn,
            "INSERT INTO answers (id, client_id, query_id, session_id, kind, feedback, "
            "received_at) VALUES ('another-row-key', 'answer-one', 'q4', 's2', "
            "'feedback', 0, :now)",
        )
    engine.dispose()


def test_0002_downgrades_and_upgrades_again(settings: Settings) -> None:
    migrate(settings)
    cfg = alembic_config(settings)
    command.downgrade(cfg, "0001")
    command.upgrade(cfg, "0002")
    migrate(settings)
