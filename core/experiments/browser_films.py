"""Clips as people now see them: state clips drawn by the page's renderer, in Chromium.

The live path films a clip as a state clip (`StateRecorder`) and the participant's
browser draws it with three.js (web/js/scene/). `browser_films` is the counterpart of
`core.experiments.pixel_films.server_films` for that path: it films each preference clip
as a state clip (the same controller, truth, candidate and seed, so the same run), draws
it in the standalone viewer (web/viewer.html) at the render workers' size in headless
Chromium (WebGL2 on SwiftShader where there is no GPU), reads every frame the EGL clip
would hold back from the WebGL canvas (ticks 0, 2, 4, ... and the last, as
`core.render.state_video.state_frames` picks them) and encodes them into an MP4 with the
render worker's encoder settings, so the pixel teacher reads it unchanged.

One Chromium, one page and one small loopback file server (web/ at /static/, three.js
at /static/vendor/three/, the manifests and clips at /fixtures/) serve a whole run:
`BrowserPage` is opened once and shared by every `browser_films` block.

Playwright is a development dependency (`pip install -e .[dev]`) and the browser is
Debian's `chromium`; both are looked for only when browser frames are asked for.
"""

from __future__ import annotations

import base64
import http.server
import mimetypes
import tempfile
import threading
import zlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from importlib import resources
from pathlib import Path
from types import TracebackType
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np

from core.clips import PreferenceSimulator, worker_renderer
from core.clips.simulators import FilmedPreference
from core.experiments.chromium import CHROMIUM_FLAGS, find_chromium
from core.policy.controller import LowLevelController
from core.render.encode import Clip, Frame
from core.render.manifest import task_manifest
from core.render.renderer import ClipRenderer
from core.render.state_clip import STATE_FPS, StateClip, StateRecorder, decode_state_clip
from core.types import Task

SIZE = (320, 240)
"""The render workers' clip size, the pixel teacher's calibrated one
(`core.experiments.pixel_films.SERVER_SIZE`)."""
FIXTURES = "/fixtures"
RELOAD_EVERY = 200
"""Clips one page load draws before the viewer is opened afresh (bounds what a long run
leaves behind in the page)."""
PAGE_TIMEOUT_MS = 60_000


class BrowserUnavailable(RuntimeError):
    """Browser frames were asked for where Playwright, Chromium or three.js is missing."""


def web_dir() -> Path:
    """The pages and their assets: the top-level `web` package, or the checkout's web/."""
    try:
        return Path(str(resources.files("web")))
    except ModuleNotFoundError:  # an install made before web/ became a package
        return Path(__file__).resolve().parents[2] / "web"


def three_dir() -> Path:
    """three.js's ES modules: copied next to the pages in a wheel, npm's in a checkout."""
    web = web_dir()
    for d in (web / "vendor" / "three", web.parent / "node_modules" / "three" / "build"):
        if (d / "three.module.js").is_file():
            return d
    raise BrowserUnavailable("browser frames need three.js: run `npm ci` in the checkout")


def chromium_path(given: str | None = None) -> str:
    """The Chromium to drive (`find_chromium`), or BrowserUnavailable saying how to get one."""
    path = find_chromium(given)
    if path is None:
        raise BrowserUnavailable(
            "browser frames need Chromium: install Debian's `chromium` "
            "(or set COACHLAB_CHROMIUM to a Chromium executable)"
        )
    return path


def frame_indices(n_frames: int, fps: int) -> list[int]:
    """The state-clip frames an `fps` clip holds: every (20 / fps)th tick and the last."""
    if fps <= 0 or STATE_FPS % fps:
        raise ValueError(f"fps={fps} must divide the tick rate {STATE_FPS} Hz")
    stride = STATE_FPS // fps
    return [k for k in range(n_frames) if k % stride == 0 or k == n_frames - 1]


# -- the file server ------------------------------------------------------------------------


class _Files:
    """What the loopback server answers: files under two roots and bytes by path."""

    def __init__(self) -> None:
        self.roots = [("/static/vendor/three/", three_dir()), ("/static/", web_dir())]
        self.blobs: dict[str, tuple[bytes, str]] = {}
        self.lock = threading.Lock()

    def get(self, path: str) -> tuple[bytes, str] | None:
        with self.lock:
            hit = self.blobs.get(path)
        if hit is not None:
            return hit
        for prefix, root in self.roots:
            if not path.startswith(prefix):
                continue
            target = (root / path[len(prefix) :]).resolve()
            if not target.is_relative_to(root.resolve()) or not target.is_file():
                return None
            kind = mimetypes.guess_type(target.name)[0] or "application/octet-stream"
            if target.suffix == ".js":
                kind = "text/javascript"
            return target.read_bytes(), kind
        return None


def _handler(files: _Files) -> type[http.server.BaseHTTPRequestHandler]:
    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            hit = files.get(unquote(urlsplit(self.path).path))
            if hit is None:
                self.send_error(404)
                return
            body, kind = hit
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: Any) -> None:
            del format, args

    return Handler


# -- the page -------------------------------------------------------------------------------

_CAPTURE = """async (ks) => {
  const v = window.coachlabViewer;
  const gl = v.player.renderer.getContext();
  const w = gl.drawingBufferWidth, h = gl.drawingBufferHeight, m = w * h * 4;
  const bufs = [new Uint8Array(m), new Uint8Array(m)];
  const out = new Uint8Array(ks.length * w * h * 3);
  ks.forEach((k, n) => {
    v.renderFrame(k);
    const cur = bufs[n % 2], prev = bufs[(n + 1) % 2];
    // Read back in the task that drew it: the drawing buffer holds the frame until then.
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, cur);
    // RGB, each frame less the one before (mod 256): deflate then shrinks it ~30x.
    for (let i = 0, o = n * w * h * 3; i < m; i += 4, o += 3) {
      out[o] = n ? cur[i] - prev[i] : cur[i];
      out[o + 1] = n ? cur[i + 1] - prev[i + 1] : cur[i + 1];
      out[o + 2] = n ? cur[i + 2] - prev[i + 2] : cur[i + 2];
    }
  });
  const packed = new Blob([out]).stream().pipeThrough(new CompressionStream("deflate-raw"));
  const blob = await new Response(packed).blob();
  const url = await new Promise((resolve, reject) => {
    const r = new FileReader();
    r.onload = () => resolve(r.result);
    r.onerror = () => reject(r.error);
    r.readAsDataURL(blob);
  });
  return [w, h, url.slice(url.indexOf(",") + 1)];
}"""
"""Draws frames `ks` of the loaded clip and returns their RGB pixels, bottom row first,
as base64 of the raw-deflated differences between consecutive frames (the first as is)."""

_LOAD = """async ([manifestUrl, clipUrl]) => {
  await window.coachlabViewer.player.load({ manifestUrl, clipUrl });
  return window.coachlabViewer.player.frames;
}"""


class BrowserPage:
    """Headless Chromium showing the viewer page, fed from a loopback file server; `draw`
    returns the frames the page draws of a state clip. Use as a context manager.

    Playwright's sync API runs on a thread of the page's own: it refuses a thread whose
    asyncio loop is running, as it is in a caller that drives another Playwright (the
    browser tests' session browser, in the same test process)."""

    def __init__(self, size: tuple[int, int] = SIZE, chromium: str | None = None) -> None:
        self.width, self.height = size
        self.chromium = chromium
        self._stack = ExitStack()
        self._files: _Files | None = None
        self._page: Any = None
        self._errors: list[str] = []
        self._n = 0
        self.clips_drawn = 0
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="browser-page")

    def __enter__(self) -> BrowserPage:
        try:
            self._thread.submit(self._open).result()
        except BaseException:
            self._close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._close()

    def _close(self) -> None:
        try:
            self._thread.submit(self._stack.close).result()
        finally:
            self._thread.shutdown()

    def _open(self) -> None:
        try:
            from playwright.sync_api import sync_playwright
        except ImportError:
            raise BrowserUnavailable(
                "browser frames need Playwright, a development dependency: "
                "`pip install -e .[dev]` (or `pip install playwright`)"
            ) from None
        executable = chromium_path(self.chromium)
        self._files = _Files()
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _handler(self._files))
        server.daemon_threads = True
        thread = threading.Thread(target=server.serve_forever, name="browser-films", daemon=True)
        thread.start()
        self._stack.callback(thread.join, 5)
        self._stack.callback(server.server_close)
        self._stack.callback(server.shutdown)
        self.base = f"http://127.0.0.1:{server.server_address[1]}"
        pw = self._stack.enter_context(sync_playwright())
        browser = pw.chromium.launch(executable_path=executable, args=CHROMIUM_FLAGS)
        self._stack.callback(browser.close)
        context = browser.new_context(
            viewport={"width": self.width + 40, "height": self.height + 40},
            device_scale_factor=1,
        )
        self._page = context.new_page()
        self._page.set_default_timeout(PAGE_TIMEOUT_MS)
        self._page.on("pageerror", lambda exc: self._errors.append(str(exc)))

    def _serve(self, data: bytes) -> tuple[str, str]:
        """Fixture URLs for a state clip and its task's manifest."""
        assert self._files is not None, "open the page first (with BrowserPage(...):)"
        header = decode_state_clip(data).header
        task = str(header["task"])
        manifest = f"{FIXTURES}/manifest-{task}-{header['manifest']}.json"
        self._n += 1
        clip = f"{FIXTURES}/clip-{self._n}.bin"
        with self._files.lock:
            if manifest not in self._files.blobs:
                self._files.blobs[manifest] = (task_manifest(task)[1], "application/json")
            # One clip at a time is served: drop the last one's bytes.
            for old in [p for p in self._files.blobs if p.startswith(f"{FIXTURES}/clip-")]:
                del self._files.blobs[old]
            self._files.blobs[clip] = (data, "application/octet-stream")
        return manifest, clip

    def _viewer(self, manifest: str, clip: str) -> None:
        page = self._page
        page.goto(
            f"{self.base}/static/viewer.html?manifest={manifest}&clip={clip}"
            f"&mode=color&width={self.width}&height={self.height}"
        )
        try:
            page.wait_for_function("() => window.coachlabViewer && window.coachlabViewer.ready")
            page.evaluate("() => window.coachlabViewer.ready")
        except Exception as err:
            raise RuntimeError(f"the viewer did not start: {self._errors or err}") from err

    def draw(self, data: bytes, fps: int) -> list[Frame]:
        """The page's frames of state clip `data` at `fps`, as (H, W, 3) uint8 RGB."""
        return self._thread.submit(self._draw, data, fps).result()

    def _draw(self, data: bytes, fps: int) -> list[Frame]:
        manifest, clip = self._serve(data)
        n = int(decode_state_clip(data).header["frames"])
        if self.clips_drawn % RELOAD_EVERY == 0:
            self._viewer(manifest, clip)
        else:  # the page stays: its player loads the next clip (manifests are cached)
            self._page.evaluate(_LOAD, [manifest, clip])
        if self._errors:
            raise RuntimeError(f"the viewer failed: {self._errors}")
        ks = frame_indices(n, fps)
        w, h, b64 = self._page.evaluate(_CAPTURE, ks)
        if (w, h) != (self.width, self.height):
            raise RuntimeError(f"the page drew {w}x{h}, not {self.width}x{self.height}")
        packed = zlib.decompress(base64.b64decode(b64), -zlib.MAX_WBITS)
        deltas = np.frombuffer(packed, np.uint8).reshape(len(ks), h, w, 3)
        raw = np.cumsum(deltas, axis=0, dtype=np.uint8)  # mod 256, as the page took them
        self.clips_drawn += 1
        # WebGL's rows run bottom-up.
        return [np.ascontiguousarray(f[::-1]) for f in raw]


# -- the films --------------------------------------------------------------------------------


class BrowserFilms(PreferenceSimulator):
    """A `PreferenceSimulator` whose clips are what the page draws: each is filmed as a
    state clip, drawn by `page` and encoded by `encoder`'s writer (the render worker's
    settings) into an MP4 `Clip`, in place of the EGL one."""

    def __init__(
        self, page: BrowserPage, encoder: ClipRenderer, controller: LowLevelController
    ) -> None:
        super().__init__(StateRecorder(), lambda _task: controller)
        self.page = page
        self.encoder = encoder

    def film(
        self,
        task: Task,
        true_phi: float,
        candidate: float,
        seed: int,
        max_ticks: int | None = None,
    ) -> FilmedPreference:
        state = super().film(task, true_phi, candidate, seed, max_ticks)
        assert isinstance(state.clip, StateClip)
        with self.encoder.writer() as writer:
            writer.extend(self.page.draw(state.clip.data, self.encoder.fps))
            clip: Clip = writer.finish()
        return FilmedPreference(clip, state.run)


@contextmanager
def browser_films(controller: LowLevelController, page: BrowserPage) -> Iterator[BrowserFilms]:
    """`BrowserFilms` on an open `page`, writing MP4s into a throwaway clip dir."""
    with tempfile.TemporaryDirectory(prefix="coachlab-legibility-browser-") as tmp:
        encoder = worker_renderer(tmp, page.width, page.height)
        try:
            yield BrowserFilms(page, encoder, controller)
        finally:
            encoder.close()
