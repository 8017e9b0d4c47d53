"""The scene manifest: what the page needs to draw a task's scene, from its compiled model.

Built from the `mjModel` the simulation runs (never a second scene description): the
visible geoms (groups 0-2, alpha > 0, as MuJoCo's default `mjvOption` draws them) and
sites, each posed in the frame of its *weld root* (the nearest ancestor body with a
joint, or the world), so the page moves a body's geoms as one group from one streamed
pose; compiled meshes as float32/int32 arrays; the lights; the clip cameras, resolved
by MuJoCo's own `mjv_updateScene` (position, forward, up, frustum); and the look of
the decorations the EGL clips draw (force colours and band, grid colours).

A manifest is content-addressed: `manifest_digest` hashes its canonical JSON, so the
server serves it once per task and model version as an immutable resource.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import json
from typing import Any, Literal

import mujoco
import numpy as np

from core.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE
from core.render import decor, overlay
from core.render.camera import CAMERA_PRESETS, CameraPreset, Inset
from core.render.renderer import (
    DEFAULT_WIDTH,
    GOAL_DISC_LIFT,
    GOAL_DISC_RADIUS,
    INSET_MARGIN,
    PLAIN_PLANE_RGBA,
    SHADOW_LIFT,
    SHADOW_RADIUS,
    SHADOW_RGBA,
)
from core.sim.scene import Scene

MANIFEST_VERSION = 1
"""Bump when the manifest's layout changes: its digest, and every clip naming it, change."""

VISIBLE_GROUPS = 3
"""MuJoCo's default `mjvOption` shows geom and site groups 0, 1 and 2."""

ObjectClass = Literal["robot", "tool", "desk", "cube", "target", "goal", "floor", "marker"]
CLASS_IDS: dict[str, int] = {
    "robot": 1,
    "tool": 2,
    "desk": 3,
    "cube": 4,
    "target": 5,
    "goal": 6,
    "floor": 7,
    "marker": 8,
}
"""The object classes of the fidelity check and the page's id pass (0: background)."""

GEOM_TYPES = {
    mujoco.mjtGeom.mjGEOM_PLANE: "plane",
    mujoco.mjtGeom.mjGEOM_SPHERE: "sphere",
    mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
    mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid",
    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
    mujoco.mjtGeom.mjGEOM_BOX: "box",
    mujoco.mjtGeom.mjGEOM_MESH: "mesh",
}
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)


def _f(v: Any) -> list[float]:
    """Floats rounded to float32's precision: the manifest is stable across platforms."""
    return [float(np.float32(x)) for x in np.ravel(v)]


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode()


def weld_roots(model: mujoco.MjModel) -> list[int]:
    """The bodies whose poses a state clip streams: every weld root but the world."""
    return sorted({int(w) for w in model.body_weldid if int(w) != 0})


def _relative(
    root_pos: np.ndarray, root_quat: np.ndarray, pos: np.ndarray, xmat: np.ndarray
) -> tuple[list[float], list[float]]:
    """A world pose (pos, 3x3 xmat) in the frame of a root body (pos, quat)."""
    inv = np.zeros(4)
    mujoco.mju_negQuat(inv, root_quat)
    local = np.zeros(3)
    mujoco.mju_rotVecQuat(local, pos - root_pos, inv)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, xmat.reshape(-1))
    rel = np.zeros(4)
    mujoco.mju_mulQuat(rel, inv, quat)
    return _f(local), _f(rel)


def _object_class(scene: Scene, kind: str, i: int) -> ObjectClass:
    m = scene.model
    body = int(m.geom_bodyid[i] if kind == "geom" else m.site_bodyid[i])
    if kind == "site":
        if i == scene.target_site:
            return "target"
        return "goal" if i == scene.goal_site else "marker"
    if i == scene.desk_geom:
        return "desk"
    if scene.cube_body >= 0 and body == scene.cube_body:
        return "cube"
    if body == scene.tool_body:
        return "tool"
    if body != 0:
        return "robot"
    return "floor" if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE else "robot"


def _geom_rgba(m: mujoco.MjModel, i: int) -> list[float]:
    """MuJoCo's rule: a material's colour wins over a geom's default rgba. Planes are
    drawn untextured (the live clips' plain floor, `PLAIN_PLANE_RGBA`)."""
    if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_PLANE:
        return _f(PLAIN_PLANE_RGBA)
    rgba = m.geom_rgba[i]
    if m.geom_matid[i] >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = m.mat_rgba[m.geom_matid[i]]
    return _f(rgba)


def _objects(scene: Scene, data: mujoco.MjData) -> list[dict[str, Any]]:
    m = scene.model
    out: list[dict[str, Any]] = []
    for kind, n in (("geom", m.ngeom), ("site", m.nsite)):
        for i in range(n):
            group = int(m.geom_group[i] if kind == "geom" else m.site_group[i])
            rgba = _geom_rgba(m, i) if kind == "geom" else _f(m.site_rgba[i])
            if group >= VISIBLE_GROUPS or rgba[3] <= 0.0:
                continue
            body = int(m.geom_bodyid[i] if kind == "geom" else m.site_bodyid[i])
            root = int(m.body_weldid[body])
            pos = data.geom_xpos[i] if kind == "geom" else data.site_xpos[i]
            xmat = data.geom_xmat[i] if kind == "geom" else data.site_xmat[i]
            local, quat = _relative(data.xpos[root], data.xquat[root], pos, xmat)
            gtype = int(m.geom_type[i] if kind == "geom" else m.site_type[i])
            size = m.geom_size[i] if kind == "geom" else m.site_size[i]
            obj: dict[str, Any] = {
                "kind": kind,
                "id": i,
                "name": (m.geom(i).name if kind == "geom" else m.site(i).name) or None,
                "root": root,
                "type": GEOM_TYPES[mujoco.mjtGeom(gtype)],
                "size": _f(size),
                "pos": local,
                "quat": quat,
                "rgba": rgba,
                "class": _object_class(scene, kind, i),
            }
            if kind == "geom" and gtype == mujoco.mjtGeom.mjGEOM_MESH:
                obj["mesh"] = int(m.geom_dataid[i])
            out.append(obj)
    return out


def _meshes(m: mujoco.MjModel) -> list[dict[str, Any]]:
    out = []
    for k in range(m.nmesh):
        v0, nv = int(m.mesh_vertadr[k]), int(m.mesh_vertnum[k])
        f0, nf = int(m.mesh_faceadr[k]), int(m.mesh_facenum[k])
        out.append(
            {
                "vert": _b64(m.mesh_vert[v0 : v0 + nv].astype(np.float32)),
                "face": _b64(m.mesh_face[f0 : f0 + nf].astype(np.int32)),
            }
        )
    return out


def _lights(m: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
    h = m.vis.headlight
    lights = [
        {
            "pos": _f(data.light_xpos[i]),
            "dir": _f(data.light_xdir[i]),
            "directional": bool(m.light_type[i] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL),
            "diffuse": _f(m.light_diffuse[i]),
            "ambient": _f(m.light_ambient[i]),
            "specular": _f(m.light_specular[i]),
        }
        for i in range(m.nlight)
    ]
    headlight = {
        "ambient": _f(h.ambient),
        "diffuse": _f(h.diffuse),
        "specular": _f(h.specular),
        "active": bool(h.active),
    }
    return {"lights": lights, "headlight": headlight}


def gl_camera(m: mujoco.MjModel, data: mujoco.MjData, cam: mujoco.MjvCamera) -> dict[str, Any]:
    """The GL camera MuJoCo draws `cam` with (its own `mjv_updateScene`): position, forward
    and up in the world, and the frustum at the near plane (metres)."""
    scn = mujoco.MjvScene(m, maxgeom=m.ngeom + m.nsite + 16)
    mujoco.mjv_updateScene(
        m, data, mujoco.MjvOption(), None, cam, int(mujoco.mjtCatBit.mjCAT_ALL), scn
    )
    # MuJoCo draws a mono view from the average of its two stereo eyes (camera[0] alone
    # is the left eye, half an inter-pupil distance to the side).
    c = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])
    return {
        "pos": _f(c.pos),
        "forward": _f(c.forward),
        "up": _f(c.up),
        "near": float(np.float32(c.frustum_near)),
        "far": float(np.float32(c.frustum_far)),
        "bottom": float(np.float32(c.frustum_bottom)),
        "top": float(np.float32(c.frustum_top)),
        "center": float(np.float32(c.frustum_center)),
    }


def _anchors(scene: Scene, data: mujoco.MjData) -> dict[str, Any]:
    """The points an inset view follows (`Inset.anchor`), each in its weld root's frame."""
    m = scene.model
    out = {}
    for name, site in (("tool", scene.tool_site), ("target", scene.target_site)):
        root = int(m.body_weldid[m.site_bodyid[site]])
        pos, _ = _relative(
            data.xpos[root], data.xquat[root], data.site_xpos[site], data.site_xmat[site]
        )
        out[name] = {"root": root, "pos": pos, "site": site}
    return out


def _inset(inset: Inset) -> dict[str, Any]:
    return {
        "anchor": inset.anchor,
        "offset": _f(inset.offset),
        "distance": inset.distance,
        "azimuth": inset.azimuth,
        "elevation": inset.elevation,
        "width": inset.width,
        "xray": inset.xray,
        "shadow": inset.shadow,
    }


def _cameras(m: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, preset in CAMERA_PRESETS.items():
        entry: dict[str, Any] = {
            "orbit": _orbit(preset),
            "gl": gl_camera(m, data, preset.mjv_camera()),
            "inset": None if preset.inset is None else _inset(preset.inset),
        }
        out[name] = entry
    return out


def _orbit(p: CameraPreset) -> dict[str, Any]:
    return {
        "lookat": _f(p.lookat),
        "distance": p.distance,
        "azimuth": p.azimuth,
        "elevation": p.elevation,
    }


def _decor() -> dict[str, Any]:
    """The decorations' look, the values core.render.decor and overlay draw with."""
    return {
        "force": {
            "contact_min": CONTACT_MIN_FORCE,
            "safe_max": SAFE_MAX_FORCE,
            "full_scale": overlay.BAR_FULL_SCALE,
            "none_rgba": _f(overlay.NO_CONTACT_RGBA),
            "safe_rgba": _f(overlay.IN_BAND_RGBA),
            "unsafe_rgba": _f(overlay.UNSAFE_RGBA),
        },
        "grid": {
            "cell_rgba": _f(decor.CELL_RGBA),
            "wiped_rgba": _f(decor.WIPED_RGBA),
            "current_rgba": _f(decor.CURRENT_RGBA),
            "target_rgba": _f(decor.TARGET_RGBA),
            "arrow_rgba": _f(decor.ARROW_RGBA),
            "lift": decor.LIFT,
            "outline_width": decor.OUTLINE_WIDTH,
            "gap": decor.CELL_GAP,
        },
        "goal_rgba": _f(decor.GOAL_RGBA),
        "goal_disc": {
            "radius": GOAL_DISC_RADIUS,
            "half_height": decor.DISC_HALF_HEIGHT,
            "lift": GOAL_DISC_LIFT,
        },
        "shadow": {
            "rgba": _f(SHADOW_RGBA),
            "radius": SHADOW_RADIUS,
            "half_height": decor.DISC_HALF_HEIGHT,
            "lift": SHADOW_LIFT,
        },
        "inset_margin_px": INSET_MARGIN,
        "reference_width_px": DEFAULT_WIDTH,
        "inset_border_rgb": list(overlay.INSET_BORDER),
    }


@functools.cache
def reference_scene(task: str) -> Scene:
    """`task`'s scene as compiled, before any world sets its φ or markers: what the
    manifest describes. One per process and task; never stepped."""
    return Scene(task)  # type: ignore[arg-type]


@functools.cache
def task_manifest(task: str) -> tuple[str, bytes]:
    """(digest, canonical JSON bytes) of `task`'s manifest, built once per process."""
    body = scene_manifest(reference_scene(task))
    data = canonical_json(body)
    return hashlib.sha256(data).hexdigest(), data


def canonical_json(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def manifest_digest(task: str) -> str:
    return task_manifest(task)[0]


def scene_manifest(scene: Scene) -> dict[str, Any]:
    """The manifest of `scene`'s model at its reference pose (qpos0 kinematics)."""
    m = scene.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    roots = weld_roots(m)
    return {
        "version": MANIFEST_VERSION,
        "task": scene.task,
        "bodies": [{"id": b, "name": m.body(b).name or None} for b in roots],
        "objects": _objects(scene, data),
        "meshes": _meshes(m),
        **_lights(m, data),
        "cameras": _cameras(m, data),
        "fovy": float(m.vis.global_.fovy),
        "znear": float(m.vis.map.znear * m.stat.extent),
        "zfar": float(m.vis.map.zfar * m.stat.extent),
        "decor": _decor(),
        "classes": CLASS_IDS,
        "anchors": _anchors(scene, data),
        "tool_geom": scene.tool_geom,
        "cube_root": int(m.body_weldid[scene.cube_body]) if scene.cube_body >= 0 else None,
    }
