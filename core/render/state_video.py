"""EGL frames of a state clip: the MP4 of exactly what the page drew.

A state clip holds the world pose of every moving body per tick. Written into an
`MjData` (body, geom and site poses, derived from each weld root as the manifest does),
they are all `mjv_updateScene` reads, so `ClipRenderer.frame` draws the same state the
page draws, decorations included, without simulating anything again. Used where pixels
are needed off the live path: the MP4 fallback for a browser without WebGL2, exports
with videos, the replay page's fallback and the pixel teacher.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from core.planner.grid import GridSpec
from core.render.decor import GridDecor
from core.render.encode import Clip, Frame
from core.render.renderer import ClipRenderer
from core.render.state_clip import STATE_FPS, DecodedStateClip, decode_state_clip
from core.sim.scene import Scene


@dataclass
class _Rigid:
    """Poses of bodies, geoms and sites relative to their weld root, at qpos0."""

    body_root: NDArray[np.int64]
    body_pos: NDArray[np.float64]
    body_quat: NDArray[np.float64]
    geom_root: NDArray[np.int64]
    geom_pos: NDArray[np.float64]
    geom_quat: NDArray[np.float64]
    site_root: NDArray[np.int64]
    site_pos: NDArray[np.float64]
    site_quat: NDArray[np.float64]


def _relative(
    m: mujoco.MjModel, d: mujoco.MjData, roots: NDArray[np.int64], pos: NDArray, xmat: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = len(roots)
    out_pos, out_quat = np.zeros((n, 3)), np.zeros((n, 4))
    inv, q = np.zeros(4), np.zeros(4)
    for i, r in enumerate(roots):
        mujoco.mju_negQuat(inv, d.xquat[r])
        mujoco.mju_rotVecQuat(out_pos[i], pos[i] - d.xpos[r], inv)
        mujoco.mju_mat2Quat(q, xmat[i])
        mujoco.mju_mulQuat(out_quat[i], inv, q)
    return out_pos, out_quat


def _rigid(scene: Scene) -> _Rigid:
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    weld = m.body_weldid.astype(np.int64)
    body_root = weld
    geom_root = weld[m.geom_bodyid]
    site_root = weld[m.site_bodyid]
    bp, bq = _relative(m, d, body_root, d.xpos, d.xmat)
    gp, gq = _relative(m, d, geom_root, d.geom_xpos, d.geom_xmat)
    sp, sq = _relative(m, d, site_root, d.site_xpos, d.site_xmat)
    return _Rigid(body_root, bp, bq, geom_root, gp, gq, site_root, sp, sq)


class StatePoser:
    """Writes a state clip's frames into a task scene's `MjData` for rendering."""

    def __init__(self, task: str) -> None:
        self.scene = Scene(task)  # type: ignore[arg-type]
        self.rigid = _rigid(self.scene)
        m = self.scene.model
        self._ref_geom_pos = m.geom_pos.copy()
        self._ref_site_pos = m.site_pos.copy()
        self._changes: list[tuple[int, dict[str, dict[str, list[float]]]]] = []
        self._placed = 0

    def prepare(self, clip: DecodedStateClip) -> None:
        """The world of this clip: its overrides (desk height, markers)."""
        h = clip.header
        self._changes = [(0, h["overrides"])] + [(int(k), ov) for k, ov in h["override_changes"]]
        self._placed = 0
        self.scene.desk_height = float(h["desk_height"])
        self._place(h["overrides"])

    def _place(self, overrides: dict[str, dict[str, list[float]]]) -> None:
        m = self.scene.model
        m.geom_pos[:] = self._ref_geom_pos
        m.site_pos[:] = self._ref_site_pos
        for i, pos in overrides.get("geom", {}).items():
            m.geom_pos[int(i)] = pos
        for i, pos in overrides.get("site", {}).items():
            m.site_pos[int(i)] = pos
        mujoco.mj_forward(m, self.scene.data)  # world-body geoms and sites, lights

    def pose(self, clip: DecodedStateClip, k: int) -> None:
        """Frame `k`'s poses: every body, geom and site on a moving weld root."""
        now = max(j for j, (at, _) in enumerate(self._changes) if at <= k)
        if now != self._placed:  # a marker moved (frames may be skipped: the latest wins)
            self._placed = now
            self._place(self._changes[now][1])
        d, r = self.scene.data, self.rigid
        root_pos = dict.fromkeys([0], np.zeros(3))
        root_quat = dict.fromkeys([0], np.array([1.0, 0, 0, 0]))
        for j, b in enumerate(clip.header["bodies"]):
            p = clip.poses[k, j].astype(np.float64)
            root_pos[int(b)], root_quat[int(b)] = p[:3], p[3:] / np.linalg.norm(p[3:])
        for roots, lpos, lquat, xpos, xmat, xquat in (
            (r.body_root, r.body_pos, r.body_quat, d.xpos, d.xmat, d.xquat),
            (r.geom_root, r.geom_pos, r.geom_quat, d.geom_xpos, d.geom_xmat, None),
            (r.site_root, r.site_pos, r.site_quat, d.site_xpos, d.site_xmat, None),
        ):
            q = np.zeros(4)
            for i, root in enumerate(roots):
                root = int(root)
                if root == 0:
                    continue
                mujoco.mju_rotVecQuat(xpos[i], lpos[i], root_quat[root])
                xpos[i] += root_pos[root]
                mujoco.mju_mulQuat(q, root_quat[root], lquat[i])
                mujoco.mju_quat2Mat(xmat[i], q)
                if xquat is not None:
                    xquat[i] = q


def _grid(clip: DecodedStateClip, k: int) -> GridDecor | None:
    g = clip.header.get("grid")
    if g is None:
        return None
    spec = GridSpec(int(g["rows"]), int(g["cols"]), tuple(g["x_range"]), tuple(g["y_range"]))
    mask = int(clip.wiped[k])
    wiped = frozenset(
        (r, c) for r in range(spec.rows) for c in range(spec.cols) if mask >> spec.index(r, c) & 1
    )
    cur, tgt = g.get("current"), g.get("target")
    return GridDecor(
        spec, wiped, None if cur is None else tuple(cur), None if tgt is None else tuple(tgt)
    )


def state_frames(data: bytes, renderer: ClipRenderer, poser: StatePoser) -> Iterator[Frame]:
    """The EGL frames of state clip `data` at the renderer's fps (its last tick always)."""
    clip = decode_state_clip(data)
    if clip.header["task"] != poser.scene.task:
        raise ValueError(f"a {clip.header['task']} clip posed in a {poser.scene.task} scene")
    poser.prepare(clip)
    stride = renderer.tick_stride(STATE_FPS)
    n = int(clip.header["frames"])
    goal = clip.header.get("goal_xy")
    for k in range(n):
        if k % stride and k != n - 1:
            continue
        poser.pose(clip, k)
        nominal = float(clip.nominal[k])
        yield renderer.frame(
            poser.scene,
            force=float(clip.force[k]),
            nominal_force=None if np.isnan(nominal) else nominal,
            grid=_grid(clip, k),
            goal_xy=None if goal is None else (float(goal[0]), float(goal[1])),
            camera=str(clip.header["camera"]),
        )


def state_clip_video(data: bytes, key: str, renderer: ClipRenderer, poser: StatePoser) -> Clip:
    """The MP4 of state clip `data`, named by its key and the renderer's settings; the one
    on disk when it was made before."""
    done = renderer.lookup({"state_clip": key})
    if done is not None:
        return done
    return renderer.write_clip(state_frames(data, renderer, poser), {"state_clip": key})
