"""answer quality control

Empty: answer quality control needed no schema change (it reads query roles, 0004).
Kept so that databases already stamped with this revision still migrate.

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
