"""Fidelity of the page's three.js renderer (web/js/scene/) against MuJoCo.

States from both tasks are recorded as state clips (`StateRecorder`, the expert, the
preference clip runner and a feedback step), the viewer page draws them in a real
Chromium (WebGL2 through SwiftShader) with its id pass, and MuJoCo renders the same
states with segmentation (`core.render.segmentation`): per-class mask IoU and projected
key points must agree. The page and three.js come from a real `coachlab serve`; the
manifest and clip bytes are served by intercepting same-origin fixture URLs.
"""

from __future__ import annotations

import base64
import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray
from PIL import Image

from core.clips.feedback import film_planner_step
from core.clips.filming import PreferenceCamera
from core.clips.preference import run_preference_clip
from core.envs import CONTACT_MIN_FORCE
from core.experiments.chromium import route_bytes
from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig
from core.planner.grid import Move
from core.policy.controller import ExpertController
from core.render import segmentation as seg
from core.render.manifest import task_manifest
from core.render.state_clip import (
    DecodedStateClip,
    StateClip,
    StateFrame,
    StateRecorder,
    decode_state_clip,
)
from core.sim.scene import Scene
from core.tasks import TASKS, make_env
from core.types import Task
from tests.browser.conftest import ServerProcess, open_page

pytestmark = pytest.mark.browser

FIXTURES = "/api/v1/test-fixtures"
W, H = seg.WIDTH, seg.HEIGHT
BODY_IOU = 0.95
MARKER_IOU = 0.85
MAX_POINT_PX = 2.0
REQUIRED = ("robot", "tool", "desk", "cube")
MARKERS = ("target", "goal")


class QposRecorder(StateRecorder):
    """A StateRecorder that also keeps each recorded frame's qpos and the world's marker
    positions (the model's geom and site positions): the ground truth of that frame."""

    def __init__(self, camera: str) -> None:
        super().__init__(camera)
        self.qpos: list[NDArray[np.float64]] = []
        self.model_pos: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []

    def frame(self, scene: Scene, **kwargs: Any) -> StateFrame:
        self.qpos.append(scene.data.qpos.copy())
        self.model_pos.append((scene.model.geom_pos.copy(), scene.model.site_pos.copy()))
        return super().frame(scene, **kwargs)


@dataclass
class Case:
    name: str
    task: str
    scene: Scene
    """The recorded world's scene (its model holds the world's desk and markers)."""
    clip: bytes
    recorder: QposRecorder
    frame: int
    camera: str

    def restore(self) -> None:
        """Set the scene to the recorded frame's state (qpos and the world's markers)."""
        m, d = self.scene.model, self.scene.data
        m.geom_pos[:], m.site_pos[:] = self.recorder.model_pos[self.frame]
        d.qpos[:] = self.recorder.qpos[self.frame]
        mujoco.mj_forward(m, d)


def _preference(task: Task) -> tuple[Scene, bytes, QposRecorder, DecodedStateClip]:
    env = make_env(task)
    vals = TASKS[task].candidates().values
    rec = QposRecorder(TASKS[task].camera)
    with rec.writer() as w:
        # The expert believing the true value: the sponge presses, the cube is pushed.
        camera = PreferenceCamera(rec, w)
        run_preference_clip(
            env, ExpertController(), float(vals[2]), float(vals[2]), 3, on_tick=camera
        )
        clip = w.finish()
    return env.scene, clip.data, rec, decode_state_clip(clip.data)


def record_cases() -> list[Case]:
    cases = []
    scene, data, rec, dec = _preference("wipe")
    contact = [i for i in range(len(rec.qpos)) if dec.force[i] >= CONTACT_MIN_FORCE]
    assert contact, "the expert's wipe clip never touches the desk"
    k = contact[len(contact) // 2]
    cases.append(Case("wipe-contact", "wipe", scene, data, rec, k, dec.header["camera"]))
    scene, data, rec, dec = _preference("push")
    a = scene.cube_qpos_adr
    start = rec.qpos[0][a : a + 2]
    moved = [i for i, q in enumerate(rec.qpos) if np.linalg.norm(q[a : a + 2] - start) > 0.02]
    assert moved, "the expert's push clip never moves the cube"
    k = moved[len(moved) // 2]
    cases.append(Case("push-moved", "push", scene, data, rec, k, dec.header["camera"]))
    aenv = AbstractEnv(ExpertController(), AbstractEnvConfig(rows=4, cols=4, start=(0, 1)))
    aenv.reset(seed=0)
    rec = QposRecorder("desk")
    filmed = film_planner_step(aenv, Move.UP, rec)  # type: ignore[arg-type,unused-ignore]
    assert isinstance(filmed.clip, StateClip)
    dec = decode_state_clip(filmed.clip.data)
    # Mid-step, pressing on the way to the target cell: the world has moved its goal
    # marker there once the step began (the clip's `override_changes`).
    assert dec.header["override_changes"], "the step moves no marker"
    k = max(i for i in range(dec.header["frames"] // 2) if dec.force[i] >= CONTACT_MIN_FORCE)
    assert dec.force[k] >= CONTACT_MIN_FORCE, "the feedback step does not press mid-way"
    cases.append(Case("feedback-step", "wipe", aenv.env.scene, filmed.clip.data, rec, k, "desk"))
    return cases


@pytest.fixture(scope="module")
def cases() -> list[Case]:
    return record_cases()


def route_fixtures(page: Any, cases: list[Case]) -> None:
    bodies: dict[str, tuple[bytes, str]] = {}
    for task in ("wipe", "push"):
        bodies[f"{FIXTURES}/manifest-{task}.json"] = (task_manifest(task)[1], "application/json")
    for c in cases:
        bodies[f"{FIXTURES}/clip-{c.name}.bin"] = (c.clip, "application/octet-stream")
    route_bytes(page, FIXTURES, bodies)


def viewer_url(server: ServerProcess, case: Case, mode: str) -> str:
    return (
        f"{server.url}/static/viewer.html?manifest={FIXTURES}/manifest-{case.task}.json"
        f"&clip={FIXTURES}/clip-{case.name}.bin&mode={mode}&width={W}&height={H}&frame={case.frame}"
    )


def open_viewer(page: Any, server: ServerProcess, case: Case, mode: str) -> None:
    page.goto(viewer_url(server, case, mode))
    try:
        page.wait_for_function("() => window.coachlabViewer", timeout=30_000)
    except Exception as err:
        raise AssertionError(
            f"viewer did not start: {page.js_errors} {page.console_errors}"
        ) from err
    page.evaluate("() => window.coachlabViewer.ready")
    assert page.evaluate("() => document.getElementById('clip').getContext('webgl2') !== null")


def page_classes(page: Any) -> NDArray[np.uint8]:
    """The id pass's pixels as class ids (red = class * 16)."""
    url = page.evaluate("() => document.getElementById('clip').toDataURL('image/png')")
    png = base64.b64decode(url.split(",", 1)[1])
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    assert rgb.shape == (H, W, 3), rgb.shape
    assert rgb.any(), "the page drew a blank canvas: WebGL did not render"
    return np.rint(rgb[..., 0] / 16).astype(np.uint8)


@pytest.fixture
def viewer_page(browser: Any) -> Iterator[Any]:
    pg = open_page(browser, W + 40, H + 40)
    yield pg
    pg.context.close()


def test_fidelity_masks_and_key_points(
    server: ServerProcess, viewer_page: Any, cases: list[Case]
) -> None:
    page = viewer_page
    route_fixtures(page, cases)
    failures = []
    for case in cases:
        manifest = json.loads(task_manifest(case.task)[1])
        classes: dict[str, int] = manifest["classes"]
        m, d = case.scene.model, case.scene.data
        case.restore()
        with seg.Segmenter(m) as segmenter:
            truth = segmenter.classes(d, case.camera, manifest)
            box = (
                ("cube_corners", int(np.flatnonzero(m.geom_bodyid == case.scene.cube_body)[0]))
                if case.scene.cube_body >= 0
                else ("tool_corners", case.scene.tool_geom)
            )
            alone = segmenter.drawn_alone(d, case.camera, "geom", box[1])
        open_viewer(page, server, case, "id")
        drawn = page_classes(page)
        ious = {}
        for name in REQUIRED + MARKERS:
            want = truth == classes[name]
            if not want.any():
                continue
            ious[name] = seg.iou(want, drawn == classes[name])
            floor = BODY_IOU if name in REQUIRED else MARKER_IOU
            if not ious[name] >= floor:
                failures.append(f"{case.name}: {name} IoU {ious[name]:.3f} < {floor}")
        # Key points: the page's projection against MuJoCo's camera.
        points = seg.key_points(case.scene)
        errors = {}
        for name, pts in points.items():
            ours = seg.project(manifest, case.camera, pts)
            theirs = np.array(
                page.evaluate("(p) => window.coachlabViewer.player.project(p)", pts.tolist())
            )
            errors[name] = float(np.max(np.linalg.norm(ours - theirs, axis=1)))
            if not errors[name] <= MAX_POINT_PX:
                failures.append(f"{case.name}: {name} off by {errors[name]:.2f} px")
        # ... and MuJoCo's projection against where MuJoCo drew the boxes.
        checks = {}
        bbox = seg.drawn_bbox(alone, "geom", box[1])
        if bbox is not None and box[0] in points:
            p = seg.project(manifest, case.camera, points[box[0]])
            ours_box = np.array([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])
            checks[box[0]] = float(np.max(np.abs(ours_box - np.array(bbox))))
        print(
            f"\n[fidelity] {case.name} frame {case.frame} camera {case.camera}: IoU "
            + ", ".join(f"{k} {v:.4f}" for k, v in ious.items())
            + " | key points px "
            + ", ".join(f"{k} {v:.3f}" for k, v in errors.items())
            + " | MuJoCo bbox vs projection px "
            + ", ".join(f"{k} {v:.2f}" for k, v in checks.items())
        )
        for k, v in checks.items():
            if not v <= MAX_POINT_PX:
                failures.append(f"{case.name}: {k} drawn {v:.2f} px from MuJoCo's projection")
        for name in REQUIRED:
            if name == "cube" and case.task != "push":
                continue
            if name not in ious:
                failures.append(f"{case.name}: MuJoCo shows no {name}")
    assert page.js_errors == [] and page.console_errors == []
    assert not failures, failures


def test_fidelity_viewer_reports_fps(
    server: ServerProcess, viewer_page: Any, cases: list[Case]
) -> None:
    page = viewer_page
    route_fixtures(page, cases)
    case = next(c for c in cases if c.task == "push")
    open_viewer(page, server, case, "color")
    rgb = page.evaluate(
        """() => {
        window.coachlabViewer.renderFrame(10);
        const c = document.getElementById('clip'); const o = document.createElement('canvas');
        o.width = c.width; o.height = c.height; const x = o.getContext('2d'); x.drawImage(c, 0, 0);
        const d = x.getImageData(0, 0, o.width, o.height).data; let n = 0;
        for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 0) n++;
        return [o.width, o.height, n]; }"""
    )
    assert rgb[:2] == [W, H] and rgb[2] > W * H // 2, f"colour view mostly blank: {rgb}"
    fps = page.evaluate("() => window.coachlabViewer.fps(2)")
    print(f"\n[fidelity] viewer fps at {W}x{H}, colour: {fps:.1f}")
    assert isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0
    assert page.js_errors == [] and page.console_errors == []
