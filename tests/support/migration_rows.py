"""Rows written with plain SQL into an older schema, for the migration tests: researcher
'r' owns study 'st' (wipe, feedback), and sessions in it."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from alembic import command
from sqlalchemy import Connection, CursorResult, text

from server.bootstrap import alembic_config, migrate
from server.settings import Settings

NOW = datetime(2026, 12, 1, 10, tzinfo=UTC)


def run(conn: Connection, sql: str, **params: Any) -> CursorResult[Any]:
    """`sql` with `params`, and `:now` standing for NOW."""
    return conn.execute(text(sql), {"now": NOW, **params})


def add_study(conn: Connection) -> None:
    """Researcher 'r' and its study 'st'."""
    run(
        conn,
        "INSERT INTO researchers (id, name, token_hash, created_at) VALUES ('r', 'r', 'h', :now)",
    )
    run(
        conn,
        "INSERT INTO studies (id, owner_id, name, task, mode, config, is_demo, "
        "created_at) VALUES ('st', 'r', 'n', 'wipe', 'feedback', '{}', false, :now)",
    )


def add_session(conn: Connection, sid: str, answered: int = 0) -> None:
    """An active session `sid` in study 'st', with its participant (also `sid`)."""
    run(conn, "INSERT INTO participants (id, study_id, created_at) VALUES (:s, 'st', :now)", s=sid)
    run(
        conn,
        "INSERT INTO sessions (id, study_id, participant_id, token_hash, status, seed, "
        "controller, state, answered, created_at) VALUES (:s, 'st', :s, :s, 'active', 1, "
        "'expert', '{}', :n, :now)",
        s=sid,
        n=answered,
    )


def down_and_up(settings: Settings, before: str, revision: str) -> None:
    """Migrate to head, down to `before`, up to `revision` and to head again."""
    migrate(settings)
    cfg = alembic_config(settings)
    command.downgrade(cfg, before)
    command.upgrade(cfg, revision)
    migrate(settings)
