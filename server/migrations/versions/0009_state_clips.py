"""state clips drawn in the browser

`clip_blobs`: the bytes of state clips (body poses the page draws with three.js),
content-addressed; `clips.format` and `clip_cache.format` say which kind a clip is.
Existing clips are MP4s.

Revision ID: 0009_state_clips
Revises: 0008_tutorial
Create Date: 2027-02-01 10:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0009_state_clips"
down_revision = "0008_tutorial"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "clip_blobs",
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("sha256"),
    )
    for table in ("clips", "clip_cache"):
        op.add_column(
            table, sa.Column("format", sa.String(length=8), nullable=False, server_default="mp4")
        )


def downgrade() -> None:
    for table in ("clip_cache", "clips"):
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_column("format")
    op.drop_table("clip_blobs")
