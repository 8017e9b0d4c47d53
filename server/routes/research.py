"""Researcher: sessions with live metrics, ground truth for simulators, exports."""

from __future__ import annotations

import shutil
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response, StreamingResponse
from starlette.background import BackgroundTask

from server.deps import ResearcherDep, SessionDep
from server.models import Query, StudySession
from server.routes.params import PathText, shown
from server.schemas import (
    ErrorPublic,
    QueryTruthPublic,
    SessionTimelinePublic,
)
from server.services import plots, replay, research, studies
from server.services.exports import csv_text, jsonl, parquet
from server.services.research import SessionRowPublic, SessionRowsPublic

router = APIRouter(tags=["research"])
ERRORS: dict[int | str, dict[str, object]] = {
    401: {"model": ErrorPublic},
    404: {"model": ErrorPublic},
}


def _owned_session(db: SessionDep, researcher: ResearcherDep, session_id: str) -> StudySession:
    s = db.get(StudySession, session_id)
    if s is None or s.study.owner_id != researcher.id:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"session {shown(session_id)} does not exist"
        )
    return s


@router.get("/studies/{study_id}/sessions", response_model=SessionRowsPublic, responses=ERRORS)
def list_sessions(
    study_id: PathText, db: SessionDep, researcher: ResearcherDep
) -> SessionRowsPublic:
    study = studies.get_owned(db, researcher, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    rows = research.sessions_of(db, study)
    return SessionRowsPublic(data=rows, count=len(rows))


@router.get("/sessions/{session_id}", response_model=SessionRowPublic, responses=ERRORS)
def get_session(
    session_id: PathText, db: SessionDep, researcher: ResearcherDep
) -> SessionRowPublic:
    return research.session_row(_owned_session(db, researcher, session_id))


@router.get(
    "/sessions/{session_id}/timeline", response_model=SessionTimelinePublic, responses=ERRORS
)
def get_timeline(
    session_id: PathText, db: SessionDep, researcher: ResearcherDep
) -> SessionTimelinePublic:
    """The session's replay: each query shown, its clips as the participant got them, the
    answer and response time, and the model (SI estimate or coverage) after it."""
    return replay.session_timeline(db, _owned_session(db, researcher, session_id))


@router.get(
    "/sessions/{session_id}/queries/{query_id}/truth",
    response_model=QueryTruthPublic,
    responses=ERRORS,
)
def get_truth(
    session_id: PathText, query_id: PathText, db: SessionDep, researcher: ResearcherDep
) -> QueryTruthPublic:
    """Ground truth of one query (hidden from participants): what a simulated human judges."""
    s = _owned_session(db, researcher, session_id)
    q = db.get(Query, query_id)
    if q is None or q.session_id != s.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"query {shown(query_id)} is not in {s.id}")
    return research.query_truth(db, s, q)


@router.get(
    "/sessions/{session_id}/plots/{kind}.png",
    response_class=Response,
    responses={
        200: {"content": {"image/png": {}}, "description": "the plot"},
        304: {"description": "unchanged since the ETag in If-None-Match"},
        **ERRORS,
    },
)
def session_plot(
    session_id: PathText,
    kind: plots.PlotKind,
    request: Request,
    db: SessionDep,
    researcher: ResearcherDep,
) -> Response:
    """Coverage per episode (`coverage`) or SI estimate and error per step (`si`); drawn
    only when its data changed (ETag; If-None-Match gets a 304, see `server.services.plots`)."""
    s = _owned_session(db, researcher, session_id)
    data = research.session_public(s)
    db.commit()  # drawing takes a while: hold no transaction (SQLite: writer lock) for it
    etag = plots.plot_etag(data, kind)
    # Private (a researcher's data) and revalidated on every use: the ETag says when to redraw.
    headers = {"ETag": etag, "Cache-Control": "private, no-cache"}
    if plots.etag_matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    png = _plot_cache(request).png(data, kind, etag)
    return Response(png, media_type="image/png", headers=headers)


def _plot_cache(request: Request) -> plots.PlotCache:
    cache: plots.PlotCache | None = getattr(request.app.state, "plot_cache", None)
    if cache is None:
        cache = request.app.state.plot_cache = plots.PlotCache()
    return cache


@router.get(
    "/studies/{study_id}/export",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"application/x-ndjson": {}, "text/csv": {}, "application/zip": {}},
            "description": "one row per answer (jsonl, csv); parquet: a ZIP of one table "
            "per entity and schema.json (docs/exports.md)",
        },
        **ERRORS,
    },
)
def export(
    study_id: PathText,
    request: Request,
    db: SessionDep,
    researcher: ResearcherDep,
    format: Literal["jsonl", "csv", "parquet"] = "jsonl",
) -> Response:
    study = studies.get_owned(db, researcher, study_id)
    if study is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"study {shown(study_id)} does not exist")
    db.commit()  # end this request's transaction: the export reads in its own
    factory = request.app.state.session_factory
    if format == "parquet":
        path = parquet.parquet_zip(factory, study_id)
        return FileResponse(
            path,
            media_type="application/zip",
            filename=path.name,
            background=BackgroundTask(shutil.rmtree, path.parent, ignore_errors=True),
        )
    if format == "csv":
        body, media = csv_text.export_csv(factory, study_id), "text/csv"
    else:
        body, media = jsonl.export_jsonl(factory, study_id), "application/x-ndjson"
    name = f"study-{study_id}.{format}"
    return StreamingResponse(
        body, media_type=media, headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
