"""What the browser tests share: joining by keyboard, waiting for queries, holding requests."""

from __future__ import annotations

from typing import Any

from tests.browser.conftest import TOKEN, ServerProcess

QUERY_TIMEOUT_MS = 90_000
PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 800}


def join_with_keyboard(page: Any, server: ServerProcess, study_id: str) -> None:
    page.goto(f"{server.url}/join/{study_id}")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "consent"
    page.keyboard.press("Space")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "start"
    page.keyboard.press("Enter")


def wait_for_query(page: Any, previous: str | None) -> str:
    """Wait until a new query is on screen with its answer buttons enabled."""
    page.wait_for_function(
        """(prev) => {
            const s = document.getElementById('stage');
            if (!s || s.hidden || !s.dataset.query || s.dataset.query === prev) return false;
            const view = s.dataset.kind === 'feedback' ? 'feedback-view' : 'preference-view';
            const b = document.querySelector('#' + view + ' .choices button');
            return b && !b.disabled;
        }""",
        arg=previous,
        timeout=QUERY_TIMEOUT_MS,
    )
    return str(page.evaluate("document.getElementById('stage').dataset.query"))


def wait_done(page: Any) -> None:
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)


def assert_video_plays(page: Any, selector: str) -> None:
    """readyState ≥ 2 (current data), no media error, and currentTime moves."""
    page.wait_for_function(
        "(sel) => { const v = document.querySelector(sel); return v && v.readyState >= 2; }",
        arg=selector,
        timeout=30_000,
    )
    t0 = page.evaluate("(sel) => document.querySelector(sel).currentTime", selector)
    page.wait_for_function(
        "([sel, t0]) => document.querySelector(sel).currentTime !== t0",
        arg=[selector, t0],
        timeout=15_000,
    )
    assert page.evaluate("(sel) => document.querySelector(sel).error", selector) is None


def log_in(page: Any, server: ServerProcess) -> None:
    page.goto(f"{server.url}/dashboard")
    page.fill("#token", TOKEN)
    page.press("#token", "Enter")
    page.wait_for_selector("#app:not([hidden])")


class Gate:
    """Holds the page's GET /session/next requests while closed; `open` lets them through.

    Playwright's sync API calls the route handler while the test waits on the page, so a
    held request stays unanswered until the test opens the gate.
    """

    PATTERN = "**/api/v1/session/next*"

    def __init__(self, page: Any) -> None:
        self.page = page
        self.held: list[Any] = []
        self.closed = False
        page.route(self.PATTERN, self._handle)

    def _handle(self, route: Any) -> None:
        if self.closed:
            self.held.append(route)
        else:
            route.continue_()

    def close(self) -> None:
        self.closed = True

    def wait_held(self, timeout_ms: int = 30_000) -> None:
        """Wait until the page has asked for its next query and is being held."""
        waited = 0
        while not self.held:
            self.page.wait_for_timeout(50)
            waited += 50
            assert waited < timeout_ms, "the page never asked for its next query"

    def open(self) -> None:
        self.closed = False
        held, self.held = self.held, []
        for route in held:
            route.continue_()


def box(page: Any, selector: str) -> dict[str, float]:
    """The element's getBoundingClientRect, with the viewport and scroll offsets."""
    result: dict[str, float] = page.evaluate(
        """(sel) => {
            const el = document.querySelector(sel);
            if (!el) return null;
            const r = el.getBoundingClientRect();
            return {top: r.top, left: r.left, bottom: r.bottom, right: r.right,
                    width: r.width, height: r.height,
                    vw: window.innerWidth, vh: window.innerHeight, scrollY: window.scrollY};
        }""",
        selector,
    )
    assert result is not None, f"no element {selector}"
    return result


def assert_clip_draws(page: Any, frame: str, kind: str = "canvas") -> None:
    """The clip in `frame` (a .clip-frame) is shown as `kind` ("canvas": drawn by the
    page's three.js renderer; "video": an MP4), its clock moves, and (a canvas) what is
    on screen is a picture, not a blank."""
    page.wait_for_function(
        "([sel, kind]) => { const f = document.querySelector(sel); "
        "return f && f.clipView && f.clipView.kind === kind && f.clipView.element; }",
        arg=[frame, kind],
        timeout=30_000,
    )
    if kind == "video":
        assert_video_plays(page, f"{frame} video")
        return
    t0 = page.evaluate("(sel) => document.querySelector(sel).clipView.currentTime", frame)
    page.wait_for_function(
        "([sel, t0]) => document.querySelector(sel).clipView.currentTime !== t0",
        arg=[frame, t0],
        timeout=15_000,
    )
    assert_not_blank(page, f"{frame} canvas")


def assert_not_blank(page: Any, selector: str) -> None:
    """A screenshot of the element (what the compositor shows) has many colours."""
    import io

    import numpy as np
    from PIL import Image

    png = page.locator(selector).screenshot()
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3)
    colours = len(np.unique(pixels, axis=0))
    assert colours > 50 and pixels.std() > 10, (selector, colours, float(pixels.std()))
