"""FastAPI dependencies: the DB session, the researcher, the participant's session."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Researcher, StudySession
from server.security import hash_token
from server.services.participation import session_by_token
from server.settings import Settings

bearer = HTTPBearer(auto_error=False)


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_db(request: Request) -> Iterator[Session]:
    """A session per request. Routes that write call `db.commit()` themselves before they
    return, so a response is only sent for what is committed; anything else rolls back."""
    factory = request.app.state.session_factory
    with factory() as db:
        try:
            yield db
            db.commit()
        except Exception:
            db.rollback()
            raise


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
SessionDep = Annotated[Session, Depends(get_db)]
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]


def _unauthorized(what: str) -> HTTPException:
    return HTTPException(
        status.HTTP_401_UNAUTHORIZED,
        f"missing or invalid {what} bearer token",
        headers={"WWW-Authenticate": "Bearer"},
    )


def get_researcher(db: SessionDep, creds: Credentials) -> Researcher:
    if creds is None:
        raise _unauthorized("researcher")
    r = db.scalar(select(Researcher).where(Researcher.token_hash == hash_token(creds.credentials)))
    if r is None:
        raise _unauthorized("researcher")
    return r


def get_participant(db: SessionDep, creds: Credentials) -> StudySession:
    if creds is None:
        raise _unauthorized("participant session")
    s = session_by_token(db, creds.credentials)
    if s is None:
        raise _unauthorized("participant session")
    return s


ResearcherDep = Annotated[Researcher, Depends(get_researcher)]
ParticipantDep = Annotated[StudySession, Depends(get_participant)]
