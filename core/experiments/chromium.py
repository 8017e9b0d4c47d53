"""Headless Chromium as CoachLab drives it: the flags, where the browser is, and serving a
page bytes that Python made. One definition for the browser films of the legibility
experiment, `coachlab bench page` and the browser tests."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    # Without these Chromium dials out at start, and a closed network refuses it.
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # WebGL2 without a GPU: ANGLE on SwiftShader (a CPU rasteriser) draws the clips.
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--enable-webgl",
    "--ignore-gpu-blocklist",
]


def find_chromium(given: str | None = None) -> str | None:
    """`given`, $COACHLAB_CHROMIUM, Debian's /usr/bin/chromium or one on PATH; None if
    there is none."""
    for candidate in (
        given,
        os.environ.get("COACHLAB_CHROMIUM"),
        "/usr/bin/chromium",
        shutil.which("chromium"),
        shutil.which("chromium-browser"),
    ):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def route_bytes(page: Any, prefix: str, bodies: dict[str, tuple[bytes, str]]) -> None:
    """Answer the page's requests under path `prefix` with `bodies` (path -> (bytes,
    content type)), 404 for any other path there; matched on the path alone, so the
    viewer's own URL may name them in its query."""

    def handle(route: Any) -> None:
        hit = bodies.get(urlsplit(route.request.url).path)
        if hit is None:
            route.fulfill(status=404, body="no such fixture")
        else:
            route.fulfill(status=200, body=hit[0], content_type=hit[1])

    page.route(lambda url: urlsplit(url).path.startswith(prefix + "/"), handle)
