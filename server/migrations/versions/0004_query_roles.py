"""query roles

`queries.role`: what an answer to the query is for ('learn', 'catch', 'repeat',
'practice'); only 'learn' answers feed the models. Existing rows are all 'learn'.

Revision ID: 0004_query_roles
Revises: 0003_retry_join
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004_query_roles"
down_revision = "0003_retry_join"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column(
        "queries",
        sa.Column("role", sa.String(length=16), nullable=False, server_default="learn"),
    )


def downgrade() -> None:
    with op.batch_alter_table("queries", schema=None) as batch_op:
        batch_op.drop_column("role")
