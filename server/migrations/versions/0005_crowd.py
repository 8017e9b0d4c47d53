"""crowd-platform participants and questionnaire

`studies.id_salt`: each study's key for hashing crowd-platform ids (existing studies get
a fresh one here). `participants`: the platform, the hashed id (unique within a study),
the clear id where the study asks, the platform's study and submission ids, and when
consent was declined. `questionnaire_answers`: one row per questionnaire item of a
session.

Revision ID: 0005_crowd
Revises: 0004_query_roles
Create Date: 2027-01-12 10:00:00
"""

from __future__ import annotations

import secrets

import sqlalchemy as sa
from alembic import op

revision = "0005_crowd"
down_revision = "0004_query_roles"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column("studies", sa.Column("id_salt", sa.String(length=64), nullable=True))
    studies = sa.table("studies", sa.column("id", sa.String), sa.column("id_salt", sa.String))
    conn = op.get_bind()
    for (study_id,) in conn.execute(sa.select(studies.c.id)).all():
        conn.execute(
            studies.update().where(studies.c.id == study_id).values(id_salt=secrets.token_hex(32))
        )
    with op.batch_alter_table("participants", schema=None) as batch_op:
        batch_op.add_column(sa.Column("platform", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("platform_id_hash", sa.String(length=64), nullable=True))
        batch_op.add_column(sa.Column("platform_id", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("platform_study_id", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("platform_session_id", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("declined_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.create_index(
            "uq_participants_study_platform_id", ["study_id", "platform_id_hash"], unique=True
        )
    op.create_table(
        "questionnaire_answers",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("session_id", sa.String(length=32), nullable=False),
        sa.Column("item_id", sa.String(length=40), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("rating", sa.Integer(), nullable=True),
        sa.Column("text", sa.String(length=5000), nullable=True),
        sa.Column("received_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["session_id"], ["sessions.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("session_id", "item_id", name="uq_questionnaire_answers_item"),
    )
    with op.batch_alter_table("questionnaire_answers", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_questionnaire_answers_session_id"), ["session_id"], unique=False
        )


def downgrade() -> None:
    with op.batch_alter_table("questionnaire_answers", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_questionnaire_answers_session_id"))
    op.drop_table("questionnaire_answers")
    with op.batch_alter_table("participants", schema=None) as batch_op:
        batch_op.drop_index("uq_participants_study_platform_id")
        for column in (
            "declined_at",
            "platform_session_id",
            "platform_study_id",
            "platform_id",
            "platform_id_hash",
            "platform",
        ):
            batch_op.drop_column(column)
    with op.batch_alter_table("studies", schema=None) as batch_op:
        batch_op.drop_column("id_salt")
