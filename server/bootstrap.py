"""Start-up chores: apply Alembic migrations, ensure the researcher, create demo studies."""

from __future__ import annotations

import hmac
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.db import lock_schema, make_engine, transaction
from server.models import Researcher, Study
from server.schemas import StudyCreate
from server.security import (
    RESEARCHER_SECRETS,
    SCRYPT_PREFIX,
    hash_secret,
    hash_token,
    verify_secret,
)
from server.services.studies import create_study
from server.settings import Settings

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def alembic_config(settings: Settings) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", settings.database_url.replace("%", "%%"))
    return cfg


def migrate(settings: Settings) -> None:
    """`alembic upgrade head` against the configured database, in one transaction under
    `lock_schema`: of processes starting at once, one migrates, the others wait for its
    commit and then find the schema at head (no "already exists" or unique violation)."""
    engine = make_engine(settings)
    with engine.connect() as conn:
        lock_schema(conn)  # begins the transaction Alembic then runs in (and commits below)
        cfg = alembic_config(settings)
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
        conn.commit()
    engine.dispose()


def salted_researchers(db: Session) -> list[tuple[Researcher, str]]:
    """(row, stored hash) of every researcher whose secret is stored salted (operator
    secrets), oldest first."""
    rows = db.scalars(
        select(Researcher)
        .where(Researcher.token_hash.startswith(SCRYPT_PREFIX, autoescape=True))
        .order_by(Researcher.created_at, Researcher.id)
    )
    return [(r, r.token_hash) for r in rows]


def researcher_for_token(db: Session, token: str) -> Researcher | None:
    """The researcher a presented bearer token belongs to, or None: a generated token by
    its SHA-256 (one indexed lookup), an operator secret by scrypt, remembered for a
    while after a match (`server/security.py: VerifiedSecrets`)."""

    def by_hash(h: str) -> Researcher | None:
        r = db.scalar(select(Researcher).where(Researcher.token_hash == h))
        return r if r is not None and hmac.compare_digest(r.token_hash, h) else None

    return RESEARCHER_SECRETS.find(token, by_hash, lambda: salted_researchers(db))


def ensure_researcher(db: Session, settings: Settings) -> Researcher:
    """The researcher row of the configured secret (made on first start), its secret
    stored salted: a row stored by an earlier version as plain SHA-256 is rewritten."""
    secret = settings.researcher_token
    r = db.scalar(select(Researcher).where(Researcher.token_hash == hash_token(secret)))
    if r is not None:
        r.token_hash = hash_secret(secret)  # upgrade a legacy unsalted row in place
    else:
        r = next((row for row, h in salted_researchers(db) if verify_secret(secret, h)), None)
    if r is None:
        r = Researcher(name="researcher", token_hash=hash_secret(secret))
        db.add(r)
    db.flush()
    RESEARCHER_SECRETS.remember(secret, r.token_hash)  # this process's requests skip scrypt
    return r


# -- demo studies ---------------------------------------------------------------------------
# What a visitor tries first, so each shows its learning: SI starts from the prior (the
# pretrained read of the probe slices is within millimetres of the truth already, where
# answers can only make it worse), and feedback episodes are short enough that several
# end inside the session (the dashboard's coverage column shows finished episodes).

DEMO_WIPE = StudyCreate.model_validate(
    {
        "name": "Demo: teach the wiping planner (feedback steps and preferences)",
        "task": "wipe",
        "mode": "both",
        "grid_rows": 3,
        "grid_cols": 3,
        # 3x3 needs 8 moves to wipe every cell; 10 leaves two spare, so the budget's 20
        # feedback steps hold two whole episodes (3·R·C = 27 would finish none).
        "episode_steps": 10,
        "budget": 40,
        "coach_alpha": 1.0,
        "si_start": "prior",
        "tutorial": True,
        "quality": {"practice_feedback": 1, "practice_preference": 1},
    }
)
DEMO_PUSH = StudyCreate.model_validate(
    {
        "name": "Demo: which cube mass? (2-way preferences)",
        "task": "push",
        "mode": "preference",
        "budget": 20,
        "si_start": "prior",
        "tutorial": True,
        "quality": {"practice_preference": 2},
    }
)
DEMO_STUDIES = (DEMO_WIPE, DEMO_PUSH)


def ensure_demo_studies(db: Session, owner: Researcher) -> list[Study]:
    """A demo study of each task, unless any study exists already."""
    if db.scalar(select(func.count()).select_from(Study)):
        return []
    return [create_study(db, owner, s, is_demo=True) for s in DEMO_STUDIES]


def bootstrap(settings: Settings, factory: sessionmaker[Session], demo: bool = True) -> list[Study]:
    """Researcher row for the configured token, and demo studies if the store has none.

    Under `lock_schema`: servers starting at once on one database make one row each."""
    with transaction(factory) as db:
        lock_schema(db)
        researcher = ensure_researcher(db, settings)
        return ensure_demo_studies(db, researcher) if demo else []
