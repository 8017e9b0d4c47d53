"""answer ids unique per session

Revision ID: 0002
Revises: 0001
Create Date: 2027-01-04 10:00:00

The client's answer id was the answers table's primary key, so it was unique across
every session: a second session sending an id the first had used got 409, which told it
the id was taken. Now the client's id is `client_id`, unique per (session_id, client_id);
the primary key `id` stays the row's key (jobs and model versions refer to it), which
existing rows keep.

No table is rebuilt (SQLite cannot drop a table other rows refer to while foreign keys
are on, and migrations run in one transaction, where that pragma cannot change): the
column is added NOT NULL with an empty default, filled from `id`, and the uniqueness is a
unique index, which both SQLite and PostgreSQL create in place. PostgreSQL then drops the
default; on SQLite it stays (every insert names client_id).

Answers stored before client times were checked can hold a shown_at/answered_at in 1 BC
(0001-01-01T00:00:00+14:00 is 0000-12-31T10:00:00Z), which PostgreSQL keeps but no
reader can hand back, so every read of the row (the replay, the update job, the export)
failed. Client times before 0001-01-02 UTC are cleared (PostgreSQL only: SQLite kept the
wall time without its offset, which reads back).
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column(
        "answers",
        sa.Column("client_id", sa.String(length=64), nullable=False, server_default=""),
    )
    op.execute("UPDATE answers SET client_id = id")
    if op.get_bind().dialect.name == "postgresql":
        op.alter_column("answers", "client_id", server_default=None)
        for column in ("shown_at", "answered_at"):
            op.execute(
                f"UPDATE answers SET {column} = NULL "
                f"WHERE {column} < TIMESTAMPTZ '0001-01-02 00:00:00+00'"
            )
    op.create_index(
        "ix_answers_session_client_id", "answers", ["session_id", "client_id"], unique=True
    )


def downgrade() -> None:
    op.drop_index("ix_answers_session_client_id", table_name="answers")
    with op.batch_alter_table("answers", schema=None) as batch_op:
        batch_op.drop_column("client_id")
