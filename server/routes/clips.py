"""Clips: content-addressed MP4s, scene manifests, and a session's own clips (state clips
the page draws, and their MP4s made on demand), all cached as immutable."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response
from sqlalchemy.orm import Session

from server.deps import ParticipantDep, ResearcherDep, SessionDep, SettingsDep, run_unit
from server.models import StudySession
from server.routes.params import PathText, shown
from server.schemas import ErrorPublic
from server.security import clip_path
from server.services import clip_access
from server.services.clip_access import ClipNotFound, OnDemandVideos
from server.settings import Settings
from server.statuses import ClipFormat

router = APIRouter(tags=["clips"])
IMMUTABLE = "public, max-age=31536000, immutable"
PRIVATE_IMMUTABLE = "private, max-age=31536000, immutable"
"""A session's clips: the same bytes forever, but only for the reader who was let in."""
STATE_MEDIA = "application/vnd.coachlab.state-clip"
CLIP_ERRORS: dict[int | str, dict[str, object]] = {
    c: {"model": ErrorPublic} for c in (401, 403, 404, 422)
}


def _not_modified(request: Request, etag: str, headers: dict[str, str]) -> Response | None:
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    return None


@router.get(
    "/clips/{name}",
    response_class=FileResponse,
    responses={
        200: {"content": {"video/mp4": {}}, "description": "the clip"},
        206: {"content": {"video/mp4": {}}, "description": "a byte range of the clip"},
        304: {"description": "not modified"},
        404: {"model": ErrorPublic},
    },
)
def get_clip(name: PathText, request: Request, settings: SettingsDep) -> Response:
    sha, _, ext = name.partition(".")
    path = clip_path(settings.clip_root, sha) if ext == "mp4" else None
    if path is None or not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no clip named {shown(name)}")
    etag = f'"{sha}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    return _not_modified(request, etag, headers) or FileResponse(
        path, media_type="video/mp4", headers=headers
    )


@router.get(
    "/scenes/{name}",
    response_class=Response,
    responses={
        200: {"content": {"application/json": {}}, "description": "the scene manifest"},
        304: {"description": "not modified"},
        404: {"model": ErrorPublic},
    },
)
def get_manifest(name: PathText, request: Request) -> Response:
    """A task's scene manifest (core.render.manifest), named by its sha256."""
    digest, _, ext = name.partition(".")
    data = clip_access.manifest_bytes(digest) if ext == "json" else None
    if data is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no scene named {shown(name)}")
    etag = f'"{digest}"'
    headers = {"ETag": etag, "Cache-Control": IMMUTABLE}
    return _not_modified(request, etag, headers) or Response(
        data, media_type="application/json", headers=headers
    )


def _split(name: str) -> tuple[str, Literal["state", "mp4"]]:
    clip_id, _, ext = name.partition(".")
    if ext not in ("state", "mp4") or not clip_id:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"no clip named {shown(name)} (expected <id>.state|.mp4)"
        )
    return clip_id, "state" if ext == "state" else "mp4"


def _videos(request: Request) -> OnDemandVideos:
    videos: OnDemandVideos | None = getattr(request.app.state, "on_demand_videos", None)
    if videos is None:
        videos = request.app.state.on_demand_videos = OnDemandVideos(request.app.state.settings)
    return videos


@dataclass(frozen=True)
class _Found:
    """What a clip request needs from the store, read in one short unit of work."""

    etag: str
    data: bytes | None = None
    """A state clip's bytes (<id>.state)."""
    path: Path | None = None
    """An MP4 clip's file."""
    state_video: tuple[str, bytes, str] | None = None
    """A state clip whose MP4 is asked for: (sha256, bytes, task) to make it from."""


def _find(db: Session, session_id: str, clip_id: str, ext: str, videos: OnDemandVideos) -> _Found:
    try:
        return _look_up(db, session_id, clip_id, ext, videos)
    finally:
        db.commit()  # a read: end the transaction (on SQLite, the writer lock) at once


def _look_up(
    db: Session, session_id: str, clip_id: str, ext: str, videos: OnDemandVideos
) -> _Found:
    session = db.get(StudySession, session_id)
    assert session is not None
    clip = clip_access.session_clip(db, session, clip_id)
    etag = f'"{clip.sha256}-{ext}"'
    if ext == "state":
        return _Found(etag, data=clip_access.state_bytes(db, clip))
    if clip.format != ClipFormat.STATE:
        return _Found(etag, path=clip_access.video_path(db, clip, videos))
    task = clip_access.task_of(db, clip)
    return _Found(etag, state_video=(clip.sha256, clip_access.state_bytes(db, clip), task))


async def _serve(
    request: Request, db: SessionDep, settings: Settings, session_id: str, name: str
) -> Response:
    clip_id, ext = _split(name)
    videos = _videos(request)
    try:
        # Units of DB work as the other async routes run them (`run_unit`: inline on
        # SQLite unless the writer lock is held); the MP4 is made outside any of them.
        found = await run_unit(settings, db, _find, session_id, clip_id, ext, videos)
    except ClipNotFound:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"no clip {shown(name)} in this session"
        ) from None
    headers = {"ETag": found.etag, "Cache-Control": PRIVATE_IMMUTABLE}
    if (hit := _not_modified(request, found.etag, headers)) is not None:
        return hit
    if found.data is not None:
        return Response(found.data, media_type=STATE_MEDIA, headers=headers)
    path = found.path
    if found.state_video is not None:
        path = await videos.mp4(*found.state_video)
    assert path is not None
    return FileResponse(path, media_type="video/mp4", headers=headers)


@router.get(
    "/session/clips/{name}",
    response_class=Response,
    responses={
        200: {
            "content": {STATE_MEDIA: {}, "video/mp4": {}},
            "description": "<id>.state: the state clip the page draws; <id>.mp4: its video",
        },
        304: {"description": "not modified"},
        **CLIP_ERRORS,
    },
)
async def get_session_clip(
    name: PathText,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    session: ParticipantDep,
) -> Response:
    """A clip of a query this participant was shown (and no other session's)."""
    return await _serve(request, db, settings, session.id, name)


@router.get(
    "/sessions/{session_id}/clips/{name}",
    response_class=Response,
    responses={
        200: {"content": {STATE_MEDIA: {}, "video/mp4": {}}, "description": "the clip"},
        304: {"description": "not modified"},
        **CLIP_ERRORS,
    },
)
async def get_replay_clip(
    session_id: PathText,
    name: PathText,
    request: Request,
    db: SessionDep,
    settings: SettingsDep,
    r: ResearcherDep,
) -> Response:
    """A clip of a session of the researcher's own study (the session replay)."""
    owned = await run_unit(settings, db, _owned, session_id, r.id)
    if not owned:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"session {shown(session_id)} does not exist"
        )
    return await _serve(request, db, settings, session_id, name)


def _owned(db: Session, session_id: str, researcher_id: str) -> bool:
    s = db.get(StudySession, session_id)
    owned = s is not None and s.study.owner_id == researcher_id
    db.commit()
    return owned
