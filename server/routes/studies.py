"""Researcher: create, list and read studies."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.deps import ResearcherDep, SessionDep
from server.routes.params import PathText, shown
from server.schemas import ErrorPublic, PoolPublic, StudiesPublic, StudyCreate, StudyPublic
from server.services import pool, studies

router = APIRouter(prefix="/studies", tags=["studies"])
ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": ErrorPublic},
    404: {"model": ErrorPublic},
    422: {"model": ErrorPublic},
}


@router.post("", status_code=status.HTTP_201_CREATED, response_model=StudyPublic, responses=ERRORS)
def create_study(body: StudyCreate, db: SessionDep, researcher: ResearcherDep) -> StudyPublic:
    try:
        study = studies.create_study(db, researcher, body)
    except studies.StudyInvalid as err:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, err.reasons) from None
    pool.top_up(db, study)  # its first sessions' queries are prepared before anyone joins
    out = studies.to_public(db, study)
    db.commit()
    return out


@router.get("", response_model=StudiesPublic, responses=ERRORS)
def list_studies(db: SessionDep, researcher: ResearcherDep) -> StudiesPublic:
    rows = [studies.to_public(db, s) for s in studies.list_studies(db, researcher)]
    return StudiesPublic(data=rows, count=len(rows))


@router.get("/{study_id}", response_model=StudyPublic, responses=ERRORS)
def get_study(study_id: PathText, db: SessionDep, researcher: ResearcherDep) -> StudyPublic:
    study = studies.get_owned(db, researcher, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    return studies.to_public(db, study)


@router.get("/{study_id}/pool", response_model=PoolPublic, responses=ERRORS)
def get_pool(study_id: PathText, db: SessionDep, researcher: ResearcherDep) -> PoolPublic:
    """The study's sessions made ahead of joins, and how many have their first query ready."""
    study = studies.get_owned(db, researcher, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    return pool.state(db, study)
