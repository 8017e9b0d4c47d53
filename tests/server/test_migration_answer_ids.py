"""Migration 0002 on a store with answers in it: answer ids become unique per session."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import Connection, create_engine
from sqlalchemy.exc import IntegrityError

from server.bootstrap import alembic_config, migrate
from server.settings import Settings
from tests.support.migration_rows import add_session, add_study, down_and_up, run


def _rows(conn: Connection, session: str, query: str, answer: str, shown_sql: str) -> None:
    """A session with one answered query (shown at `shown_sql`, an SQL expression) and the
    model version its update made."""
    add_session(conn, session, answered=1)
    run(
        conn,
        "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, truth, "
        "created_at) VALUES (:q, :s, 0, 0, 'feedback', 'answered', '{}', '{}', :now)",
        q=query,
        s=session,
    )
    run(
        conn,
        "INSERT INTO answers (id, query_id, session_id, kind, feedback, shown_at, "
        f"received_at) VALUES (:a, :q, :s, 'feedback', 1, {shown_sql}, :now)",
        a=answer,
        q=query,
        s=session,
    )
    run(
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
        add_study(conn)
        _rows(conn, "s1", "q1", "answer-one", bc)
        _rows(conn, "s2", "q2", "answer-two", ":now")
    engine.dispose()

    migrate(settings)  # to head, through 0002, with rows that refer to the answers

    engine = create_engine(settings.database_url)
    with engine.begin() as conn:
        got = [
            tuple(r) for r in run(conn, "SELECT id, client_id, shown_at FROM answers ORDER BY id")
        ]
        assert [(r[0], r[1]) for r in got] == [
            ("answer-one", "answer-one"),
            ("answer-two", "answer-two"),
        ]
        if pg:  # the 1 BC time is cleared, the other kept
            assert got[0][2] is None and got[1][2] is not None
        # Another session may now use an id that s1 used ...
        run(
            conn,
            "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, "
            "truth, created_at) VALUES ('q3', 's2', 1, 0, 'feedback', 'answered', '{}', "
            "'{}', :now)",
        )
        run(
            conn,
            "INSERT INTO answers (id, client_id, query_id, session_id, kind, feedback, "
            "received_at) VALUES ('fresh-row-key', 'answer-one', 'q3', 's2', 'feedback', "
            "0, :now)",
        )
    # ... but one session may not use it twice.
    with pytest.raises(IntegrityError), engine.begin() as conn:
        run(
            conn,
            "INSERT INTO queries (id, session_id, seq, branch, kind, status, payload, "
            "truth, created_at) VALUES ('q4', 's2', 2, 0, 'feedback', 'answered', '{}', "
            "'{}', :now)",
        )
        run(
            conn,
            "INSERT INTO answers (id, client_id, query_id, session_id, kind, feedback, "
            "received_at) VALUES ('another-row-key', 'answer-one', 'q4', 's2', "
            "'feedback', 0, :now)",
        )
    engine.dispose()


def test_0002_downgrades_and_upgrades_again(settings: Settings) -> None:
    down_and_up(settings, "0001", "0002")
