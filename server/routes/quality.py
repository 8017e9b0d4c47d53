"""Researcher: a study's answer quality (reliability per session, exclusions, α)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.deps import ResearcherDep, SessionDep
from server.routes.params import PathText, shown
from server.schemas import ErrorPublic, StudyQualityPublic
from server.services import reliability, studies

router = APIRouter(tags=["research"])


@router.get(
    "/studies/{study_id}/quality",
    response_model=StudyQualityPublic,
    responses={401: {"model": ErrorPublic}, 404: {"model": ErrorPublic}},
)
def study_quality(
    study_id: PathText, db: SessionDep, researcher: ResearcherDep
) -> StudyQualityPublic:
    """Per session: ε with its interval, catch accuracy, repeat agreement, median response
    time, share of "can't tell", the exclusion rule broken; Krippendorff's α on the
    queries sessions share."""
    study = studies.get_owned(db, researcher, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    return reliability.study_quality(db, study)
