"""content-keyed clips

Reserved revision (nothing changes yet): filled in by the work it names.

Revision ID: 0007_clip_cache
Revises: 0006_quality
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

revision = "0007_clip_cache"
down_revision = "0006_quality"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
