"""Page benchmark: frames/s the browser's three.js player draws state clips at, 640x480.

Starts a `coachlab serve` (a fresh data root, loopback), records a real push and a wipe
preference clip as state clips (the expert, `StateRecorder`), opens the standalone viewer
(web/viewer.html) in headless Chromium (Playwright; WebGL2 on SwiftShader when there is no
GPU) with the manifest and clip served by intercepting same-origin fixture URLs, and
measures the frames per second drawn while the clip plays (`coachlabViewer.fps`), a few
samples per task. Writes `fps_p50` (median over every sample), per-task numbers, the
Chromium version and its flags.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
from typing import Any

from core.experiments.chromium import CHROMIUM_FLAGS, find_chromium, route_bytes
from core.types import Task
from tests.support.harness import serve_subprocess

FIXTURES = "/api/v1/bench-fixtures"
WIDTH, HEIGHT = 640, 480
TOKEN = "bench-page-researcher-token-0123456789"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds per sample")
    parser.add_argument("--samples", type=int, default=3, help="samples per task")
    parser.add_argument(
        "--chromium", default=None, help="Chromium executable (default: chromium on PATH)"
    )
    parser.add_argument(
        "--mode", choices=("color", "id"), default="color", help="the player's drawing mode"
    )


def record_clip(task: Task) -> bytes:
    """A preference clip of `task` as a state clip: the expert believing the true value."""
    from core.clips.filming import PreferenceCamera
    from core.clips.preference import run_preference_clip
    from core.policy.controller import ExpertController
    from core.render.state_clip import StateRecorder
    from core.tasks import TASKS, make_env

    env = make_env(task)
    vals = TASKS[task].candidates().values
    rec = StateRecorder(TASKS[task].camera)
    with rec.writer() as w:
        phi = float(vals[len(vals) // 2])
        run_preference_clip(env, ExpertController(), phi, phi, 3, on_tick=PreferenceCamera(rec, w))
        return w.finish().data


def chromium_executable(given: str | None) -> str:
    path = find_chromium(given)
    if not path:
        raise SystemExit("no Chromium found: install it or pass --chromium")
    return path


def _record_error(errors: list[str], exc: Any) -> None:
    errors.append(str(exc))


def viewer_url(base: str, task: str, mode: str) -> str:
    return (
        f"{base}/static/viewer.html?manifest={FIXTURES}/manifest-{task}.json"
        f"&clip={FIXTURES}/clip-{task}.bin&mode={mode}&width={WIDTH}&height={HEIGHT}"
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    from core.render.manifest import task_manifest

    if args.samples < 1 or args.seconds <= 0:
        raise SystemExit("--samples must be >= 1 and --seconds > 0")
    tasks: tuple[Task, ...] = ("push", "wipe")
    bodies: dict[str, tuple[bytes, str]] = {}
    for task in tasks:
        bodies[f"{FIXTURES}/manifest-{task}.json"] = (task_manifest(task)[1], "application/json")
        bodies[f"{FIXTURES}/clip-{task}.bin"] = (record_clip(task), "application/octet-stream")
    per_task: dict[str, Any] = {}
    samples: list[float] = []
    chromium = chromium_executable(args.chromium)
    # The page and three.js from a real `coachlab serve` (the harness `bench api` uses too).
    with serve_subprocess(token=TOKEN) as srv, sync_playwright() as p:
        base = srv.url
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        try:
            version = browser.version
            for task in tasks:
                ctx = browser.new_context(
                    viewport={"width": WIDTH + 40, "height": HEIGHT + 40}, device_scale_factor=1
                )
                page = ctx.new_page()
                errors: list[str] = []
                page.on("pageerror", functools.partial(_record_error, errors))
                route_bytes(page, FIXTURES, bodies)
                page.goto(viewer_url(base, task, args.mode))
                page.wait_for_function("() => window.coachlabViewer", timeout=30_000)
                page.evaluate("() => window.coachlabViewer.ready")
                renderer = page.evaluate(
                    """() => { const gl = window.coachlabViewer.player.renderer.getContext();
                    const d = gl.getExtension('WEBGL_debug_renderer_info');
                    return d ? gl.getParameter(d.UNMASKED_RENDERER_WEBGL) : ''; }"""
                )
                page.evaluate("() => window.coachlabViewer.fps(0.5)")  # warm-up
                got = [
                    float(page.evaluate("(s) => window.coachlabViewer.fps(s)", args.seconds))
                    for _ in range(args.samples)
                ]
                info = page.evaluate("() => window.coachlabViewer.player.renderer.info.render")
                per_task[task] = {
                    "fps_p50": statistics.median(got),
                    "samples": got,
                    "frames": page.evaluate("() => window.coachlabViewer.player.frames"),
                    "draw_calls_per_frame": info.get("calls"),
                    "triangles_per_frame": info.get("triangles"),
                    "webgl_renderer": renderer,
                    "errors": errors,
                }
                samples.extend(got)
                ctx.close()
        finally:
            browser.close()
    return {
        "fps_p50": statistics.median(samples),
        "tasks": per_task,
        "width": WIDTH,
        "height": HEIGHT,
        "mode": args.mode,
        "seconds_per_sample": args.seconds,
        "chromium_version": version,
        "chromium_flags": CHROMIUM_FLAGS,
        "cpu_count": os.cpu_count(),
    }
