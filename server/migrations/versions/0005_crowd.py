"""crowd-platform participants and questionnaire

Reserved revision (nothing changes yet): filled in by the work it names.

Revision ID: 0005_crowd
Revises: 0004_query_roles
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

revision = "0005_crowd"
down_revision = "0004_query_roles"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
