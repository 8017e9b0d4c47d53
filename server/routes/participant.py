"""Participant: join a study, next query, answer, progress."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status

from server.deps import ParticipantDep, SessionDep, SettingsDep
from server.models import Study
from server.schemas import (
    AnswerCreate,
    AnswerPublic,
    ErrorPublic,
    JoinPublic,
    JoinRequest,
    NextQueryPublic,
    ProgressPublic,
)
from server.services import participation

router = APIRouter(tags=["participant"])
ERRORS: dict[int | str, dict[str, object]] = {
    c: {"model": ErrorPublic} for c in (401, 403, 404, 409, 422)
}


@router.post(
    "/studies/{study_id}/join",
    status_code=status.HTTP_201_CREATED,
    response_model=JoinPublic,
    responses=ERRORS,
)
def join(study_id: str, db: SessionDep, body: JoinRequest | None = None) -> JoinPublic:
    study = db.get(Study, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {study_id!r} does not exist")
    out = participation.join(db, study, body or JoinRequest())
    db.commit()
    return out


@router.get("/session", response_model=ProgressPublic, responses=ERRORS)
def get_progress(session: ParticipantDep) -> ProgressPublic:
    return participation.progress(session)


@router.get(
    "/session/next",
    response_model=NextQueryPublic,
    responses={**ERRORS, 202: {"model": NextQueryPublic, "description": "still rendering"}},
)
def next_query(
    db: SessionDep, session: ParticipantDep, settings: SettingsDep, response: Response
) -> NextQueryPublic:
    out = participation.next_query(db, session, settings.retry_after_s)
    db.commit()
    if out.status == "rendering":
        response.status_code = status.HTTP_202_ACCEPTED
        response.headers["Retry-After"] = str(settings.retry_after_s)
    response.headers["Cache-Control"] = "no-store"
    return out


@router.post(
    "/session/answers",
    status_code=status.HTTP_201_CREATED,
    response_model=AnswerPublic,
    responses={**ERRORS, 200: {"model": AnswerPublic, "description": "replayed retry"}},
)
def post_answer(
    body: AnswerCreate, db: SessionDep, session: ParticipantDep, response: Response
) -> AnswerPublic:
    try:
        out = participation.answer(db, session, body)
    except participation.AnswerRejected as err:
        db.rollback()
        raise HTTPException(err.status, err.reason) from None
    db.commit()  # acknowledged only once committed
    if out.replayed:
        response.status_code = status.HTTP_200_OK
    return out
