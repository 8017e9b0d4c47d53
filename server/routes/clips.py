"""Clips: content-addressed MP4s with HTTP Range support and immutable caching."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, Response

from server.deps import SettingsDep
from server.routes.params import PathText, shown
from server.schemas import ErrorPublic
from server.security import clip_path

router = APIRouter(tags=["clips"])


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
    headers = {"ETag": etag, "Cache-Control": "public, max-age=31536000, immutable"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    return FileResponse(path, media_type="video/mp4", headers=headers)
