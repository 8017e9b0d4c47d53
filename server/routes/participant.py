"""Participant: join a study, next query, answer, progress."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi import Query as QueryParam
from sqlalchemy.orm import Session

from server.db import sqlite_path
from server.deps import (
    ParticipantDep,
    ParticipantTokenDep,
    SessionDep,
    SettingsDep,
    participant_session,
    run_unit,
)
from server.models import Study, StudySession
from server.routes import crowd
from server.routes.params import PathText, shown
from server.schemas import (
    AnswerCreate,
    AnswerPublic,
    ErrorPublic,
    JoinPublic,
    JoinRequest,
    NextQueryPublic,
    ProgressPublic,
)
from server.services import join_keys, participation
from server.services.limits import JoinRefused
from server.services.waiting import MAX_WAIT_S, HeldUp, ReadyWaiter, held_up
from server.settings import Settings
from server.statuses import NextStatus

router = APIRouter(tags=["participant"])
ERRORS: dict[int | str, dict[str, object]] = {
    c: {"model": ErrorPublic} for c in (401, 403, 404, 409, 422)
}
JOIN_ERRORS = {**ERRORS, 429: {"model": ErrorPublic, "description": "joining too fast"}}


@router.post(
    "/studies/{study_id}/join",
    status_code=status.HTTP_201_CREATED,
    response_model=JoinPublic,
    # 429: the join rate limit, answered by server.join_limit before this route.
    responses={
        **JOIN_ERRORS,
        200: {"model": JoinPublic, "description": "replayed join (join_key) or resumed session"},
    },
)
def join(
    study_id: PathText, db: SessionDep, response: Response, body: JoinRequest | None = None
) -> JoinPublic:
    study = db.get(Study, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    body = body or JoinRequest()
    try:
        if body.join_key is not None and join_keys.find(
            db, study.id, body.join_key, body.external_id
        ):
            response.status_code = status.HTTP_200_OK  # a retry: the first join's session
        out = participation.join(db, study, body)
    except join_keys.JoinKeyClash as err:
        raise HTTPException(status.HTTP_409_CONFLICT, str(err)) from None
    except JoinRefused as err:  # crowd rules, capacity (docs/studies.md)
        raise crowd.refused(err) from None
    if out.resumed:
        response.status_code = status.HTTP_200_OK
    db.commit()
    return out


@router.get("/session", response_model=ProgressPublic, responses=ERRORS)
def get_progress(session: ParticipantDep) -> ProgressPublic:
    return participation.progress(session)


@router.get(
    "/session/next",
    response_model=NextQueryPublic,
    responses={
        **ERRORS,
        202: {"model": NextQueryPublic, "description": "still rendering"},
        500: {"model": ErrorPublic, "description": "a job it needs failed, no retry left"},
        503: {"model": ErrorPublic, "description": "a job it needs failed, retry scheduled"},
    },
)
async def next_query(
    request: Request,
    db: SessionDep,
    token: ParticipantTokenDep,
    settings: SettingsDep,
    response: Response,
    wait_s: Annotated[
        float,
        QueryParam(
            ge=0,
            le=MAX_WAIT_S,
            allow_inf_nan=False,
            description="long-poll: hold the request up to this many seconds until the "
            "next query is ready (0: answer at once)",
        ),
    ] = 0.0,
) -> NextQueryPublic:
    session, out, held = await run_unit(settings, db, _next_committed, token, settings)
    # No transaction is open while waiting: the wait holds no lock and no thread.
    if (
        held is None
        and out.status == NextStatus.RENDERING
        and wait_s > 0
        and await _waiter(request).wait(session.id, session.answered, wait_s)
    ):
        _, out, held = await run_unit(settings, db, _next_committed, token, settings)
    if held is not None:  # never "rendering" for a query that waits on a failed job
        headers = {"Cache-Control": "no-store"}
        if held.retry_after_s is not None:
            headers["Retry-After"] = str(held.retry_after_s)
        raise HTTPException(held.status_code, held.detail, headers=headers)
    if out.status == NextStatus.RENDERING:
        response.status_code = status.HTTP_202_ACCEPTED
        response.headers["Retry-After"] = str(settings.retry_after_s)
    response.headers["Cache-Control"] = "no-store"
    return out


def _next_committed(
    db: Session, token: str, settings: Settings
) -> tuple[StudySession, NextQueryPublic, HeldUp | None]:
    session = participant_session(db, token)
    out = participation.next_query(db, session, settings.retry_after_s)
    held = None
    if out.status == NextStatus.RENDERING:
        held = held_up(db, session.id, session.answered)
    db.commit()
    return session, out, held


def _waiter(request: Request) -> ReadyWaiter:
    waiter: ReadyWaiter | None = getattr(request.app.state, "ready_waiter", None)
    if waiter is None:
        settings: Settings = request.app.state.settings
        path = sqlite_path(settings.database_url)
        waiter = ReadyWaiter(
            request.app.state.session_factory, sqlite_path=str(path) if path else ""
        )
        request.app.state.ready_waiter = waiter
    return waiter


@router.post(
    "/session/answers",
    status_code=status.HTTP_201_CREATED,
    response_model=AnswerPublic,
    responses={**ERRORS, 200: {"model": AnswerPublic, "description": "replayed retry"}},
)
async def post_answer(
    body: AnswerCreate,
    db: SessionDep,
    token: ParticipantTokenDep,
    settings: SettingsDep,
    response: Response,
) -> AnswerPublic:
    out = await run_unit(settings, db, _answer_committed, token, body)
    if out.replayed:
        response.status_code = status.HTTP_200_OK
    return out


def _answer_committed(db: Session, token: str, body: AnswerCreate) -> AnswerPublic:
    session = participant_session(db, token, for_update=True)
    try:
        out = participation.answer(db, session, body)
    except participation.AnswerRejected as err:
        db.rollback()
        raise HTTPException(err.status, err.reason) from None
    db.commit()  # acknowledged only once committed
    return out
