"""Start-up chores: apply Alembic migrations, ensure the researcher, create demo studies."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.db import make_engine, transaction
from server.models import Researcher, Study
from server.security import hash_token
from server.services.studies import ensure_demo_studies
from server.settings import Settings

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def alembic_config(settings: Settings) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", settings.database_url.replace("%", "%%"))
    return cfg


def migrate(settings: Settings) -> None:
    """`alembic upgrade head` against the configured database."""
    engine = make_engine(settings)
    with engine.connect() as conn:
        cfg = alembic_config(settings)
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
        conn.commit()
    engine.dispose()


def ensure_researcher(db: Session, settings: Settings) -> Researcher:
    h = hash_token(settings.researcher_token)
    r = db.scalar(select(Researcher).where(Researcher.token_hash == h))
    if r is None:
        r = Researcher(name="researcher", token_hash=h)
        db.add(r)
        db.flush()
    return r


def bootstrap(settings: Settings, factory: sessionmaker[Session], demo: bool = True) -> list[Study]:
    """Researcher row for the configured token, and demo studies if the store has none."""
    with transaction(factory) as db:
        researcher = ensure_researcher(db, settings)
        return ensure_demo_studies(db, researcher) if demo else []
