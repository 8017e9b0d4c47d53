"""Alembic environment: the URL comes from the Config (set by server.bootstrap.migrate).

Online migrations run under `server.db.lock_schema` (an advisory lock on PostgreSQL), so
two processes migrating one database at once take turns: the second finds the first's
work committed and has nothing left to do.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from server.db import lock_schema
from server.models import Base

config = context.config
target_metadata = Base.metadata


def run_migrations_offline() -> None:
    context.configure(
        url=config.get_main_option("sqlalchemy.url"),
        target_metadata=target_metadata,
        literal_binds=True,
        render_as_batch=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:  # server.bootstrap.migrate: it locked and it commits
        lock_schema(connection)  # (again: re-entrant within the transaction)
        context.configure(
            connection=connection, target_metadata=target_metadata, render_as_batch=True
        )
        with context.begin_transaction():
            context.run_migrations()
        return
    engine = create_engine(str(config.get_main_option("sqlalchemy.url")))
    with engine.connect() as conn:
        lock_schema(conn)  # held until the commit below
        context.configure(connection=conn, target_metadata=target_metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
        conn.commit()
    engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
