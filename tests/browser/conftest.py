"""Browser tests: Debian's Chromium driven by Playwright against a real `coachlab serve`.

They skip, with the reason, only when no Chromium is installed and CI is unset; under
CI a missing browser is an error (`.ci/run` installs chromium).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from core.experiments.chromium import CHROMIUM_FLAGS, find_chromium
from tests.support.harness import free_port, serve_argv, serve_env, stop_process, wait_healthy

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
TOKEN = "browser-researcher-token-0123456789"
CHROMIUM_ARGS = [
    *CHROMIUM_FLAGS,
    "--disable-quic",
    "--autoplay-policy=no-user-gesture-required",  # the MP4 studies' <video> clips
]


def chromium_path() -> str | None:
    return find_chromium()


class ServerProcess:
    """`coachlab serve` on a fixed port and data root, so it can be stopped and restarted."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.db_path = root / "data" / "coachlab.db"
        self.proc: subprocess.Popen[bytes] | None = None
        self.env = serve_env(root, TOKEN)

    def start(self, timeout: float = 90.0) -> None:
        log = (self.root / "serve.log").open("ab")
        self.proc = subprocess.Popen(
            serve_argv(self.port, "--no-pretrain"),
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        wait_healthy(self.url, self.proc, self.root / "serve.log", timeout)

    def stop(self) -> None:
        if self.proc is None:
            return
        stop_process(self.proc, 15)
        self.proc = None

    def api(self) -> httpx.Client:
        return httpx.Client(
            base_url=f"{self.url}/api/v1",
            timeout=30.0,
            headers={"Authorization": f"Bearer {TOKEN}"},
        )

    def create_study(self, **config: Any) -> str:
        with self.api() as c:
            r = c.post("/studies", json=config)
            r.raise_for_status()
            return str(r.json()["id"])


@pytest.fixture(scope="session")
def chromium() -> str:
    path = chromium_path()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is not installed but CI is set: .ci/run must install it")
        pytest.skip("no Chromium on this machine (install Debian's `chromium`; CI does)")
    return path


@pytest.fixture(scope="session")
def browser(chromium: str) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[ServerProcess]:
    srv = ServerProcess(tmp_path)
    srv.start()
    yield srv
    srv.stop()


def open_page(browser: Any, width: int = 1280, height: int = 800) -> Any:
    """A page in a fresh context that records uncaught exceptions (`js_errors`) and what
    the console logged as an error (`console_errors`, with the URL of any failed load)."""
    context = browser.new_context(
        viewport={"width": width, "height": height}, accept_downloads=True
    )
    pg = context.new_page()
    errors: list[str] = []
    console: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))

    def on_console(msg: Any) -> None:
        if msg.type == "error":
            where = msg.location.get("url", "") if msg.location else ""
            console.append(f"{msg.text} ({where})" if where else msg.text)

    pg.on("console", on_console)
    pg.js_errors = errors
    pg.console_errors = console
    return pg


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    pg = open_page(browser)
    yield pg
    pg.context.close()


@pytest.fixture
def phone_page(browser: Any) -> Iterator[Any]:
    """A page at 390 x 844, a phone held upright."""
    pg = open_page(browser, 390, 844)
    yield pg
    pg.context.close()


def screenshot(page: Any, name: str) -> Path:
    """Save a screenshot artifact (also at the phone size) and return the desktop one."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"{name}-1280x800.png"
    page.set_viewport_size({"width": 1280, "height": 800})
    page.screenshot(path=str(path), full_page=True)
    page.set_viewport_size({"width": 390, "height": 844})
    page.screenshot(path=str(ARTIFACTS / f"{name}-390x844.png"), full_page=True)
    page.set_viewport_size({"width": 1280, "height": 800})
    return path
