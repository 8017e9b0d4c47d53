"""Participant routes of crowd studies: decline consent, the post-session questionnaire."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status

from server.deps import (
    ParticipantDep,
    ParticipantTokenDep,
    SessionDep,
    participant_session,
)
from server.models import Study
from server.routes.params import PathText, shown
from server.schemas import (
    CompletionPublic,
    DeclineRequest,
    ErrorPublic,
    QuestionnaireAnswers,
    QuestionnairePublic,
    QuestionnaireStored,
)
from server.services import crowd, participation, questionnaire
from server.services.limits import JoinRefused
from server.services.studies import session_config, study_config

router = APIRouter(tags=["participant"])
ERRORS: dict[int | str, dict[str, object]] = {
    c: {"model": ErrorPublic} for c in (401, 403, 404, 409, 422, 429)
}


def refused(err: JoinRefused) -> HTTPException:
    headers = {"Retry-After": str(err.retry_after_s)} if err.retry_after_s else None
    return HTTPException(err.status, err.reason, headers=headers)


@router.post(
    "/studies/{study_id}/decline",
    response_model=CompletionPublic,
    # 429: the join rate limit (server.join_limit), which declining counts against too.
    responses=ERRORS,
)
def decline(
    study_id: PathText, db: SessionDep, body: DeclineRequest | None = None
) -> CompletionPublic:
    """The participant declines consent: recorded as a screened-out session (a crowd study
    answers with its screen-out code and URL), and the platform id cannot start later."""
    study = db.get(Study, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    try:
        out = crowd.decline(db, study, study_config(study), body or DeclineRequest())
    except JoinRefused as err:
        raise refused(err) from None
    db.commit()
    return out


@router.get("/session/questionnaire", response_model=QuestionnairePublic, responses=ERRORS)
def get_questionnaire(session: ParticipantDep, db: SessionDep) -> QuestionnairePublic:
    return questionnaire.public(db, session, session_config(session))


@router.post(
    "/session/questionnaire",
    status_code=status.HTTP_201_CREATED,
    response_model=QuestionnaireStored,
    responses={**ERRORS, 200: {"model": QuestionnaireStored, "description": "replayed retry"}},
)
def post_questionnaire(
    body: QuestionnaireAnswers, db: SessionDep, token: ParticipantTokenDep, response: Response
) -> QuestionnaireStored:
    session = participant_session(db, token, for_update=True)
    try:
        answers, replayed = questionnaire.submit(db, session, session_config(session), body)
    except questionnaire.QuestionnaireRejected as err:
        db.rollback()
        raise HTTPException(err.status, err.reasons) from None
    db.commit()
    if replayed:
        response.status_code = status.HTTP_200_OK
    return QuestionnaireStored(
        answers=answers, replayed=replayed, progress=participation.progress(session)
    )
