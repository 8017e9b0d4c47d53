"""answer quality control

Reserved revision (nothing changes yet): filled in by the work it names.

Revision ID: 0006_quality
Revises: 0005_crowd
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

revision = "0006_quality"
down_revision = "0005_crowd"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
