"""FastAPI dependencies: the DB session, the researcher, the participant's session."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any, Concatenate, ParamSpec, TypeVar

from fastapi import Depends, HTTPException, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.bootstrap import researcher_for_token
from server.db import WriterBusy
from server.models import Researcher, StudySession
from server.routes.params import shown
from server.security import hash_token, looks_like_token, token_matches
from server.settings import Settings

bearer = HTTPBearer(auto_error=False)
P = ParamSpec("P")
T = TypeVar("T")


_DECLARED_QUERY: dict[int, frozenset[str]] = {}


def _query_names(dependant: Any) -> frozenset[str]:
    names = {p.alias for p in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _query_names(sub)
    return frozenset(names)


async def reject_undeclared_query(request: Request) -> None:
    """400 for a query parameter the route does not take: a typo (`?wait=5` for
    `?wait_s=5`) is refused with the names it takes, not silently ignored."""
    if not request.query_params:
        return
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None:
        return
    declared = _DECLARED_QUERY.get(id(route))
    if declared is None:
        declared = _DECLARED_QUERY[id(route)] = _query_names(dependant)
    unknown = sorted(set(request.query_params) - declared)
    if unknown:
        takes = ", ".join(sorted(declared)) or "none"
        named = ", ".join(shown(name) for name in unknown[:5])
        more = f" and {len(unknown) - 5} more" if len(unknown) > 5 else ""
        raise HTTPException(
            status.HTTP_400_BAD_REQUEST,
            f"unknown query parameter(s) {named}{more}; this route takes: {takes}",
        )


async def get_settings_dep(request: Request) -> Settings:  # no I/O: no threadpool hop
    settings: Settings = request.app.state.settings
    return settings


async def get_db(request: Request) -> AsyncIterator[Session]:
    """A session per request. Routes that write call `db.commit()` themselves before they
    return, so a response is only sent for what is committed; anything else rolls back.

    Async so that opening and closing it costs no threadpool hop (creating a Session does
    no I/O); only a transaction still open at the end is finished, in the threadpool."""
    factory = request.app.state.session_factory
    db = factory()
    try:
        yield db
        if db.in_transaction():
            await run_in_threadpool(db.commit)
    except BaseException:
        if db.in_transaction():
            await run_in_threadpool(db.rollback)
        raise
    finally:
        await run_in_threadpool(db.close) if db.in_transaction() else db.close()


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
    """The researcher whose token this is; it sees and changes only its own studies."""
    if creds is None or not looks_like_token(creds.credentials):
        raise _unauthorized("researcher")
    r = researcher_for_token(db, creds.credentials)  # generated: SHA-256; operator: scrypt
    if r is None:
        raise _unauthorized("researcher")
    return r


def participant_session(db: Session, token: str, for_update: bool = False) -> StudySession:
    """The one session `token` belongs to (401 otherwise); `for_update` locks its row
    for the rest of the transaction (FOR UPDATE on PostgreSQL; on SQLite every
    transaction holds the store's writer lock already)."""
    # The probe-slice blob is deferred on the model, so this lookup never loads it.
    stmt = select(StudySession).where(StudySession.token_hash == hash_token(token))
    s = db.scalar(stmt.with_for_update() if for_update else stmt)
    if s is None or not token_matches(token, s.token_hash):
        raise _unauthorized("participant session")
    return s


def _participant_token(creds: HTTPAuthorizationCredentials | None) -> str:
    if creds is None or not looks_like_token(creds.credentials):
        raise _unauthorized("participant session")
    return creds.credentials


async def get_participant_token(creds: Credentials) -> str:
    """A participant's bearer token, format-checked only (no I/O, no threadpool hop).

    For routes that look the session up inside their own unit of work (`run_unit`)."""
    return _participant_token(creds)


def get_participant(db: SessionDep, creds: Credentials) -> StudySession:
    """The one session this participant token belongs to.

    The lookup's transaction ends here, in the same worker thread: a transaction (and
    with it SQLite's writer lock) never stays open across the hop from this dependency
    to the route, where other requests would queue behind it. Write paths look the
    session up, locked, inside their own transaction (the answer route).
    """
    s = participant_session(db, _participant_token(creds))
    db.commit()
    return s


async def run_unit(
    settings: Settings,
    db: Session,
    fn: Callable[Concatenate[Session, P], T],
    *args: P.args,
    **kw: P.kwargs,
) -> T:
    """Run `fn(db, ...)`, one short synchronous unit of DB work (one transaction: look
    up, change, commit), for a route.

    On SQLite it runs inline on the event loop: the store takes one writer at a time
    anyway, and handing each unit to a threadpool thread cost more than the unit itself
    (GIL hand-offs between the loop and the threads; docs/hardening.md, Load). If the
    writer lock is taken, the unit's first statement raises `WriterBusy` before doing
    anything and the unit runs in the threadpool instead, where waiting is harmless. On
    PostgreSQL units always run, concurrently, in the threadpool."""
    if settings.is_sqlite:
        try:
            return fn(db, *args, **kw)
        except WriterBusy:
            db.rollback()
    return await run_in_threadpool(fn, db, *args, **kw)


ResearcherDep = Annotated[Researcher, Depends(get_researcher)]
ParticipantDep = Annotated[StudySession, Depends(get_participant)]
ParticipantTokenDep = Annotated[str, Depends(get_participant_token)]
