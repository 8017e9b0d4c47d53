"""The scene manifest: built from the compiled model, stable bytes, every visible object
in its weld root's frame, and MuJoCo's own camera."""

from __future__ import annotations

import hashlib
import json

import mujoco
import numpy as np
import pytest

from core.render.camera import CAMERA_PRESETS
from core.render.manifest import CLASS_IDS, scene_manifest, task_manifest
from core.sim.scene import Scene
from core.types import Task


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_the_manifest_is_content_addressed_and_stable(task: Task) -> None:
    digest, data = task_manifest(task)
    assert hashlib.sha256(data).hexdigest() == digest
    again = json.dumps(scene_manifest(Scene(task)), sort_keys=True, separators=(",", ":"))
    assert again.encode() == data  # a second build of the same model: the same bytes


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_every_visible_geom_is_placed_where_mujoco_puts_it(task: Task) -> None:
    scene = Scene(task)
    m, d = scene.model, scene.data
    mujoco.mj_forward(m, d)
    manifest = json.loads(task_manifest(task)[1])
    geoms = {o["id"]: o for o in manifest["objects"] if o["kind"] == "geom"}
    visible = [i for i in range(m.ngeom) if m.geom_group[i] < 3 and m.geom_rgba[i][3] > 0]
    assert sorted(geoms) == visible
    for i, obj in geoms.items():
        root = obj["root"]
        pos = np.zeros(3)
        mujoco.mju_rotVecQuat(pos, np.array(obj["pos"]), d.xquat[root])
        if m.geom_bodyid[i] != 0:  # world objects sit where the compiled model has them
            np.testing.assert_allclose(pos + d.xpos[root], d.geom_xpos[i], atol=1e-6)
        assert obj["class"] in CLASS_IDS
    classes = {o["class"] for o in manifest["objects"]}
    assert {"robot", "tool", "desk"} <= classes and ("cube" in classes) == (task == "push")


def test_the_cameras_are_mujocos_own() -> None:
    manifest = json.loads(task_manifest("wipe")[1])
    for name, preset in CAMERA_PRESETS.items():
        gl = manifest["cameras"][name]["gl"]
        o = preset
        az, el = np.radians(o.azimuth), np.radians(o.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        np.testing.assert_allclose(gl["forward"], forward, atol=1e-6)
        np.testing.assert_allclose(gl["pos"], np.array(o.lookat) - o.distance * forward, atol=1e-5)
        assert gl["top"] == pytest.approx(gl["near"] * np.tan(np.radians(manifest["fovy"] / 2)))
