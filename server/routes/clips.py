"""Clips: content-addressed MP4s, scene manifests, and a session's own clips (state clips
the page draws, and their MP4s made on demand), all cached as immutable."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response

from server.deps import ParticipantDep, ResearcherDep, SessionDep, SettingsDep
from server.models import Clip, StudySession
from server.routes.params import PathText, shown
from server.schemas import ErrorPublic
from server.security import clip_path
from server.services import clip_access
from server.services.clip_access import ClipNotFound, OnDemandVideos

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


async def _serve(request: Request, db: SessionDep, session: StudySession, name: str) -> Response:
    clip_id, ext = _split(name)
    try:
        clip = clip_access.session_clip(db, session, clip_id)
        etag = f'"{clip.sha256}-{ext}"'
        headers = {"ETag": etag, "Cache-Control": PRIVATE_IMMUTABLE}
        if (hit := _not_modified(request, etag, headers)) is not None:
            return hit
        if ext == "state":
            data = clip_access.state_bytes(db, clip)
            return Response(data, media_type=STATE_MEDIA, headers=headers)
        path = await _video(request, db, clip)
    except ClipNotFound:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"no clip {shown(name)} in this session"
        ) from None
    return FileResponse(path, media_type="video/mp4", headers=headers)


async def _video(request: Request, db: SessionDep, clip: Clip) -> Path:
    """The clip's MP4; a state clip's is made from its poses on first use, in a thread,
    with no transaction held meanwhile."""
    videos = _videos(request)
    if clip.format != "state":
        return clip_access.video_path(db, clip, videos)
    data = clip_access.state_bytes(db, clip)
    task = clip_access.task_of(db, clip)
    sha = clip.sha256
    db.commit()
    return await videos.mp4(sha, data, task)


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
    name: PathText, request: Request, db: SessionDep, session: ParticipantDep
) -> Response:
    """A clip of a query this participant was shown (and no other session's)."""
    return await _serve(request, db, session, name)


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
    session_id: PathText, name: PathText, request: Request, db: SessionDep, r: ResearcherDep
) -> Response:
    """A clip of a session of the researcher's own study (the session replay)."""
    s = db.get(StudySession, session_id)
    if s is None or s.study.owner_id != r.id:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND, f"session {shown(session_id)} does not exist"
        )
    return await _serve(request, db, s, name)
