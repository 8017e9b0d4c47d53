"""content-keyed clips and the session pool

`clip_cache`: rendered preference clips keyed by everything that determines them, so
sessions that need the same clip render it once (`server.services.rendering`);
`clips.cached` marks a query's clip taken from it. `sessions.pooled`: a session made
ahead of any participant, its first queries prepared, that a join claims
(`server.services.pool`). Existing rows are neither cached nor pooled.

Revision ID: 0007_clip_cache
Revises: 0006_quality
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007_clip_cache"
down_revision = "0006_quality"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "clip_cache",
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("size", sa.Integer(), nullable=False),
        sa.Column("frames", sa.Integer(), nullable=False),
        sa.Column("fps", sa.Float(), nullable=False),
        sa.Column("width", sa.Integer(), nullable=False),
        sa.Column("height", sa.Integer(), nullable=False),
        sa.Column("outcome", sa.JSON(), nullable=False),
        sa.Column("slices", sa.LargeBinary(), nullable=False),
        sa.Column("hits", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("key"),
    )
    op.add_column("clips", sa.Column("cached", sa.Boolean(), nullable=False, server_default="0"))
    op.add_column("sessions", sa.Column("pooled", sa.Boolean(), nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("sessions", schema=None) as batch_op:
        batch_op.drop_column("pooled")
    with op.batch_alter_table("clips", schema=None) as batch_op:
        batch_op.drop_column("cached")
    op.drop_table("clip_cache")
