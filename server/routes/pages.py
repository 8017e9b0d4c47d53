"""The browser pages: participant join links, the researcher dashboard, static assets."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

WEB_DIR = Path(__file__).resolve().parents[1] / "web"
"""The pages and their assets, shipped inside the server package (package data)."""
router = APIRouter(include_in_schema=False)


def _page(name: str) -> FileResponse:
    return FileResponse(
        WEB_DIR / name, media_type="text/html", headers={"Cache-Control": "no-cache"}
    )


@router.get("/")
def index() -> FileResponse:
    return _page("index.html")


@router.get("/join/{study_id}")
def join_page(study_id: str) -> FileResponse:
    """The participant flow; the page reads the study id from its own path."""
    return _page("participant.html")


@router.get("/dashboard")
def dashboard() -> FileResponse:
    return _page("dashboard.html")


@router.get("/favicon.ico")
def favicon() -> FileResponse:
    """The icon browsers ask for on their own (the pages link favicon.svg); a 32 x 32 ICO."""
    return FileResponse(
        WEB_DIR / "favicon.ico",
        media_type="image/x-icon",
        headers={"Cache-Control": "public, max-age=86400"},
    )
