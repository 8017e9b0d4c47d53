"""Ground truth for the page's renderer: MuJoCo's segmentation and projections of a state.

The page (web/js/scene/) draws a state clip with three.js; its id pass colours every
object by class (`manifest.CLASS_IDS`). Here MuJoCo renders the same state from the same
preset's main camera with segmentation on (no inset, no decorations, MuJoCo's default
`mjvOption`: geoms and sites of groups 0-2, as the manifest lists them), each pixel's
(object id, object type) is mapped to its manifest class, and key points (the tool tip,
the corners of the tool's and the cube's boxes) are projected to pixels through the
manifest's GL camera (the numbers the page uses), cross-checked against where MuJoCo draws.
"""

from __future__ import annotations

import math
from types import TracebackType
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from core.render.camera import CAMERA_PRESETS
from core.sim.scene import Scene

WIDTH, HEIGHT = 640, 480
"""The size the fidelity check compares at (a state clip's described size)."""

_OBJTYPES = {"geom": int(mujoco.mjtObj.mjOBJ_GEOM), "site": int(mujoco.mjtObj.mjOBJ_SITE)}


def class_tables(manifest: dict[str, Any], model: mujoco.MjModel) -> dict[int, NDArray[np.uint8]]:
    """objtype -> (object id -> class id) arrays from the manifest's objects (0: none)."""
    classes: dict[str, int] = manifest["classes"]
    tables = {
        _OBJTYPES["geom"]: np.zeros(model.ngeom, np.uint8),
        _OBJTYPES["site"]: np.zeros(model.nsite, np.uint8),
    }
    for obj in manifest["objects"]:
        tables[_OBJTYPES[obj["kind"]]][obj["id"]] = classes[obj["class"]]
    return tables


class Segmenter:
    """A segmentation renderer for one model at `width` x `height` (keep one per model:
    opening a GL context costs more than rendering)."""

    def __init__(self, model: mujoco.MjModel, width: int = WIDTH, height: int = HEIGHT) -> None:
        vis = model.vis.global_
        vis.offwidth = max(int(vis.offwidth), width)
        vis.offheight = max(int(vis.offheight), height)
        self.model = model
        self.width, self.height = width, height
        self.renderer = mujoco.Renderer(model, height, width)
        self.renderer.enable_segmentation_rendering()

    def raw(self, data: mujoco.MjData, camera: str) -> NDArray[np.int32]:
        """(H, W, 2): object id and object type per pixel (-1: background)."""
        self.renderer.update_scene(data, camera=CAMERA_PRESETS[camera].mjv_camera())
        seg: NDArray[np.int32] = self.renderer.render()
        return seg

    def drawn_alone(
        self, data: mujoco.MjData, camera: str, kind: str, objid: int
    ) -> NDArray[np.int32]:
        """The segmentation of one object drawn alone (everything else moved out of view),
        so its silhouette shows unoccluded where MuJoCo projects it."""
        self.renderer.update_scene(data, camera=CAMERA_PRESETS[camera].mjv_camera())
        scn = self.renderer.scene
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if not (g.objtype == _OBJTYPES[kind] and g.objid == objid):
                g.pos[:] = (0.0, 0.0, -1e4)
        seg: NDArray[np.int32] = self.renderer.render()
        return seg

    def classes(
        self, data: mujoco.MjData, camera: str, manifest: dict[str, Any]
    ) -> NDArray[np.uint8]:
        """(H, W) class ids (manifest `classes`; 0: background or unlisted objects)."""
        seg = self.raw(data, camera)
        out = np.zeros(seg.shape[:2], np.uint8)
        for objtype, table in class_tables(manifest, self.model).items():
            hit = (seg[..., 1] == objtype) & (seg[..., 0] >= 0)
            out[hit] = table[seg[..., 0][hit]]
        return out

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> Segmenter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def project(
    manifest: dict[str, Any],
    camera: str,
    points: NDArray[np.float64],
    width: int = WIDTH,
    height: int = HEIGHT,
) -> NDArray[np.float64]:
    """World points (N, 3) -> pixels (N, 2), x right and y down from the top-left corner,
    through the preset's main camera as the page builds it (web/js/scene/camera.js):
    the frustum of MuJoCo's resolved GL camera (`gl`), the pose of the orbit.

    MuJoCo resolves two GL cameras, the stereo eyes `ipd` apart, and draws a mono view
    through their average (`mjv_averageCamera`); the manifest's `gl` is the left eye, half
    an ipd aside, and the orbit pose is the average (`mono_gl_camera` checks it)."""
    entry = manifest["cameras"][camera]
    gl = entry["gl"]
    pos, fwd, up = orbit_pose(entry["orbit"])
    right = np.cross(fwd, up)
    tan_half = gl["top"] / gl["near"]
    aspect = width / height
    v = np.asarray(points, float).reshape(-1, 3) - pos
    z = v @ fwd
    x = (v @ right) / (z * tan_half * aspect)
    y = (v @ up) / (z * tan_half)
    return np.stack([(x + 1) / 2 * width, (1 - y) / 2 * height], axis=1)


def orbit_pose(
    orbit: dict[str, Any],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(pos, forward, up) of a MuJoCo free camera from its orbit (degrees)."""
    az, el = math.radians(orbit["azimuth"]), math.radians(orbit["elevation"])
    fwd = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    pos = np.asarray(orbit["lookat"], float) - float(orbit["distance"]) * fwd
    return pos, fwd, up


def mono_gl_camera(
    model: mujoco.MjModel, data: mujoco.MjData, camera: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(pos, forward, up) of the GL camera MuJoCo draws a mono view of `camera` with."""
    scn = mujoco.MjvScene(model, maxgeom=model.ngeom + model.nsite + 16)
    mujoco.mjv_updateScene(
        model,
        data,
        mujoco.MjvOption(),
        None,
        CAMERA_PRESETS[camera].mjv_camera(),
        int(mujoco.mjtCatBit.mjCAT_ALL),
        scn,
    )
    avg = mujoco.mjv_averageCamera(scn.camera[0], scn.camera[1])
    return np.array(avg.pos, float), np.array(avg.forward, float), np.array(avg.up, float)


def box_corners(data: mujoco.MjData, model: mujoco.MjModel, geom: int) -> NDArray[np.float64]:
    """The 8 world corners of box geom `geom`."""
    half = model.geom_size[geom]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    rot = data.geom_xmat[geom].reshape(3, 3)
    return data.geom_xpos[geom] + (signs * half) @ rot.T


def key_points(scene: Scene) -> dict[str, NDArray[np.float64]]:
    """Named world points: the tool tip, the corners of the tool geom (if a box) and of
    the cube."""
    m, d = scene.model, scene.data
    out: dict[str, NDArray[np.float64]] = {"tool_tip": d.site_xpos[scene.tool_site][None].copy()}
    if m.geom_type[scene.tool_geom] == mujoco.mjtGeom.mjGEOM_BOX:
        out["tool_corners"] = box_corners(d, m, scene.tool_geom)
    if scene.cube_body >= 0:
        geoms = np.flatnonzero(m.geom_bodyid == scene.cube_body)
        out["cube_corners"] = box_corners(d, m, int(geoms[0]))
    return out


def drawn_bbox(seg: NDArray[np.int32], kind: str, objid: int) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixel bounds of where MuJoCo drew one object (None: not drawn)."""
    hit = (seg[..., 1] == _OBJTYPES[kind]) & (seg[..., 0] == objid)
    if not hit.any():
        return None
    ys, xs = np.nonzero(hit)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def drawn_centroid(seg: NDArray[np.int32], kind: str, objid: int) -> tuple[float, float] | None:
    """Centre (x, y) of the pixels MuJoCo drew for one object (pixel centres at +0.5)."""
    hit = (seg[..., 1] == _OBJTYPES[kind]) & (seg[..., 0] == objid)
    if not hit.any():
        return None
    ys, xs = np.nonzero(hit)
    return float(xs.mean()) + 0.5, float(ys.mean()) + 0.5


def iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    """Intersection over union of two masks (NaN when both are empty)."""
    union = int(np.count_nonzero(a | b))
    return math.nan if union == 0 else int(np.count_nonzero(a & b)) / union
