"""job retry times and idempotent joins

`jobs.retry_at`: a job is not claimed before it (a failed attempt's backoff, a failed
job's cool-down). `sessions.join_key_hash` (a unique index with `study_id`: one session
per join key within a study) and `sessions.join_token_sealed`: a retried join finds its
session and hands back its token.

Nothing is rebuilt (other tables refer to both, see 0002): nullable columns are added in
place and the uniqueness is a unique index, on SQLite and PostgreSQL alike.

Jobs that failed before this revision had no automatic retry; they get one more round
from now (`retry_at` = the upgrade time), so a store that met a passing fault heals.

Revision ID: 0003_retry_join
Revises: 0002
Create Date: 2027-01-05 10:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003_retry_join"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("jobs", sa.Column("retry_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("sessions", sa.Column("join_key_hash", sa.String(length=64), nullable=True))
    op.add_column("sessions", sa.Column("join_token_sealed", sa.String(length=128), nullable=True))
    op.create_index(
        "uq_sessions_study_join_key", "sessions", ["study_id", "join_key_hash"], unique=True
    )
    jobs = sa.table("jobs", sa.column("status", sa.String), sa.column("retry_at", sa.DateTime))
    op.execute(
        jobs.update().where(jobs.c.status == "failed").values(retry_at=sa.func.current_timestamp())
    )


def downgrade() -> None:
    op.drop_index("uq_sessions_study_join_key", table_name="sessions")
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_column("join_token_sealed")
        batch_op.drop_column("join_key_hash")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_column("retry_at")
