"""Researcher accounts: each has its own random bearer token and sees only its own studies."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Researcher
from server.security import hash_token, new_token


def add_researcher(db: Session, name: str) -> tuple[Researcher, str]:
    """A new researcher and its token (shown once; only its hash is stored)."""
    token = new_token()
    r = Researcher(name=name, token_hash=hash_token(token))
    db.add(r)
    db.flush()
    return r, token


def list_researchers(db: Session) -> list[Researcher]:
    return list(db.scalars(select(Researcher).order_by(Researcher.created_at)))
