"""Migration 0005_crowd on SQLite and PostgreSQL: a study made before it gets its own id
salt, a platform id is unique within a study, and the revision goes down and up again."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import create_engine
from sqlalchemy.exc import IntegrityError

from server.bootstrap import alembic_config
from server.settings import Settings
from tests.support.migration_rows import add_session, add_study, down_and_up, run


def test_0005_salts_old_studies_and_keeps_platform_ids_unique(settings: Settings) -> None:
    cfg = alembic_config(settings)
    command.upgrade(cfg, "0004_query_roles")
    engine = create_engine(settings.database_url)
    with engine.begin() as conn:
        add_study(conn)
        add_session(conn, "s1")
        add_session(conn, "s2")
    command.upgrade(cfg, "0005_crowd")
    with engine.begin() as conn:
        (salt,) = run(conn, "SELECT id_salt FROM studies WHERE id = 'st'").one()
        assert len(bytes.fromhex(salt)) == 32
        run(conn, "UPDATE participants SET platform_id_hash = NULL")  # many without one
        run(conn, "UPDATE participants SET platform_id_hash = 'h' WHERE id = 's1'")
        run(
            conn,
            "INSERT INTO questionnaire_answers (session_id, item_id, kind, rating, received_at) "
            "VALUES ('s1', 'workload', 'likert', 4, :now)",
        )
    with pytest.raises(IntegrityError), engine.begin() as conn:
        run(conn, "UPDATE participants SET platform_id_hash = 'h' WHERE id = 's2'")
    with pytest.raises(IntegrityError), engine.begin() as conn:
        run(
            conn,
            "INSERT INTO questionnaire_answers (session_id, item_id, kind, rating, received_at) "
            "VALUES ('s1', 'workload', 'likert', 5, :now)",
        )
    engine.dispose()


def test_0005_downgrades_and_upgrades_again(settings: Settings) -> None:
    down_and_up(settings, "0004_query_roles", "0005_crowd")
