from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

from server.bootstrap import migrate
from server.models import Base
from server.settings import Settings


def test_migrations_build_the_models_on_a_fresh_database(settings: Settings) -> None:
    migrate(settings)
    migrate(settings)  # idempotent at head
    engine = create_engine(settings.database_url)
    with engine.connect() as conn:
        tables = set(inspect(conn).get_table_names())
        assert {
            "studies",
            "participants",
            "sessions",
            "queries",
            "clips",
            "answers",
            "model_versions",
            "jobs",
            "researchers",
            "alembic_version",
        } <= tables
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
        assert diff == []
        if settings.is_sqlite:
            assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
    engine.dispose()
