"""The browser pages: participant join links, the researcher dashboard, static assets."""

from __future__ import annotations

import base64
import hashlib
import re
from importlib import resources
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

WEB_DIR = Path(str(resources.files("web")))
"""The pages and their assets: the top-level `web` package, shipped as package data."""
THREE_DIRS = (WEB_DIR / "vendor" / "three", WEB_DIR.parent / "node_modules" / "three" / "build")
"""Where three.js is: copied into the wheel by setup.py, or npm's copy in a checkout."""
_IMPORT_MAP = re.compile(r'<script type="importmap">(.*?)</script>', re.S)

router = APIRouter(include_in_schema=False)


def three_dir() -> Path | None:
    """three.js's ES modules, or None when neither copy exists (a checkout before `npm
    ci`): the pages then play every clip as video."""
    return next((d for d in THREE_DIRS if (d / "three.module.js").is_file()), None)


def import_map_hashes() -> list[str]:
    """CSP sources ('sha256-...') of the pages' inline import maps, the one inline script
    the pages have (an import map cannot be loaded from a file)."""
    out = set()
    for page in WEB_DIR.glob("*.html"):
        for body in _IMPORT_MAP.findall(page.read_text()):
            digest = base64.b64encode(hashlib.sha256(body.encode()).digest()).decode()
            out.add(f"'sha256-{digest}'")
    return sorted(out)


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
