"""tutorial and practice

Empty: the tutorial and practice queries needed no schema change (practice is a
query role, 0004). Kept so that databases already stamped with it still migrate.

Revision ID: 0008_tutorial
Revises: 0007_clip_cache
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

revision = "0008_tutorial"
down_revision = "0007_clip_cache"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
