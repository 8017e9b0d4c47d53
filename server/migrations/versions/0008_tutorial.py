"""tutorial and practice

Reserved revision (nothing changes yet): filled in by the work it names.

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
