"""State clips: what the page draws, as per-tick body poses plus the overlay channels.

A state clip is the live path's clip: the server simulates, the participant's browser
draws (web/js/scene/). It holds, per 20 Hz policy tick, the world pose (position +
quaternion, float32) of every moving body of the task's manifest (`weld_roots`), the
force the EGL clip would show, the press aim, and the wiped-cells mask of a feedback
step; its JSON header names the manifest, the camera, the grid and the goal disc, and
the positions of world objects that differ from the manifest's (the desk top at this
world's height, the goal and target markers): `overrides` from the first frame, and
`override_changes` ([frame, overrides] where a marker moves during the clip, as the
goal does when a planner step starts). About 12 KB for a 3 s clip.

Wire format (little-endian throughout):

    b"CLST" | uint32 header length H | H bytes of UTF-8 JSON (space-padded to 4n)
    | float32 poses[frames, bodies, 7]   (x, y, z, qw, qx, qy, qz)
    | float32 force[frames]  | float32 nominal[frames] (NaN: none) | uint32 wiped[frames]

`StateRecorder` and `StateClipWriter` stand where `ClipRenderer` and `ClipWriter` stand
in the filming cameras (core/clips/filming.py), so a clip is filmed by one code path
whichever way it is drawn. A clip's key is the sha256 of its bytes.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.render.camera import DEFAULT_CAMERA, CameraLike
from core.render.decor import GridDecor
from core.render.manifest import manifest_digest, reference_scene, weld_roots
from core.sim.scene import Scene
from core.tasks import task_spec

MAGIC = b"CLST"
FORMAT_VERSION = 1
STATE_FPS = 20
"""One frame per 20 Hz policy tick; the page interpolates to its display's rate."""
DISPLAY_SIZE = (640, 480)
"""The size a state clip is described at (its rows' width/height): the page draws it at
the device's own resolution, 4:3 like the EGL clips."""
MAX_FRAMES = 20 * 60
"""A minute of ticks: longer headers are refused as hostile input."""
MAX_HEADER = 64 * 1024


@dataclass(frozen=True)
class StateFrame:
    """One tick: the moving bodies' world poses and the overlay channels."""

    poses: NDArray[np.float32]
    """(bodies, 7): x, y, z, qw, qx, qy, qz."""
    force: float
    nominal: float | None
    wiped: int
    """Bitmask of wiped cells (bit r*cols + c); 0 without a grid."""
    constants: dict[str, Any]
    """What stays fixed over a clip (camera, grid, goal; checked per frame) and the world
    objects' positions (`overrides`, which may change: recorded where they do)."""


@dataclass(frozen=True)
class StateClip:
    """A finished state clip: its bytes and the fields a clip row stores."""

    key: str
    """sha256 hex of `data`."""
    data: bytes
    n_frames: int
    fps: int
    width: int = DISPLAY_SIZE[0]
    height: int = DISPLAY_SIZE[1]
    cached: bool = False

    @property
    def size(self) -> int:
        return len(self.data)

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps


@functools.cache
def _reference_positions(task: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The compiled model's geom and site positions, which the manifest describes."""
    m = reference_scene(task).model
    return m.geom_pos.copy(), m.site_pos.copy()


Overrides = dict[str, dict[str, list[float]]]
_last_overrides: dict[tuple[int, str], tuple[bytes, Overrides]] = {}
"""Per model (by id): its positions' bytes and their overrides, so a frame whose world
did not change (most of them) costs one comparison, not a diff of every geom."""


def world_overrides(scene: Scene) -> Overrides:
    """Positions of world-body geoms and sites that differ from the manifest's: the
    parameters and markers a world sets on its model (desk height, goal, target)."""
    m = scene.model
    now = m.geom_pos.tobytes() + m.site_pos.tobytes()
    hit = _last_overrides.get((id(m), scene.task))
    if hit is not None and hit[0] == now:
        return hit[1]
    out = _diff_overrides(scene)
    if len(_last_overrides) > 64:
        _last_overrides.clear()
    _last_overrides[(id(m), scene.task)] = (now, out)
    return out


def _diff_overrides(scene: Scene) -> Overrides:
    m = scene.model
    ref_geom, ref_site = _reference_positions(scene.task)
    out: dict[str, dict[str, list[float]]] = {"geom": {}, "site": {}}
    for kind, now, ref, bodies in (
        ("geom", m.geom_pos, ref_geom, m.geom_bodyid),
        ("site", m.site_pos, ref_site, m.site_bodyid),
    ):
        for i in np.flatnonzero((np.abs(now - ref) > 1e-9).any(axis=1)):
            if int(bodies[i]) == 0:
                out[kind][str(int(i))] = [float(np.float32(v)) for v in now[i]]
    return out


def _grid_header(grid: GridDecor | None) -> dict[str, Any] | None:
    if grid is None:
        return None
    s = grid.spec
    return {
        "rows": s.rows,
        "cols": s.cols,
        "x_range": list(s.x_range),
        "y_range": list(s.y_range),
        "current": None if grid.current is None else list(grid.current),
        "target": None if grid.target is None else list(grid.target),
    }


def _wiped_mask(grid: GridDecor | None) -> int:
    if grid is None:
        return 0
    return sum(1 << grid.spec.index(r, c) for r, c in grid.wiped)


class StateRecorder:
    """Records state frames where `ClipRenderer` renders pixels (the same hooks)."""

    def __init__(self, camera: CameraLike = DEFAULT_CAMERA, fps: int = STATE_FPS) -> None:
        if not isinstance(camera, str):
            raise ValueError("a state clip names its camera preset; pass the preset's name")
        if fps <= 0 or STATE_FPS % fps:
            raise ValueError(f"fps={fps} must divide the tick rate {STATE_FPS} Hz")
        self.camera = camera
        self.fps = fps
        self.width, self.height = DISPLAY_SIZE

    def tick_stride(self, tick_hz: int = STATE_FPS) -> int:
        if tick_hz % self.fps:
            raise ValueError(f"fps={self.fps} must divide the tick rate {tick_hz} Hz")
        return tick_hz // self.fps

    def frame(
        self,
        scene: Scene,
        *,
        force: float | None = None,
        nominal_force: float | None = None,
        grid: GridDecor | None = None,
        goal_xy: tuple[float, float] | None = None,
        camera: CameraLike | None = None,
    ) -> StateFrame:
        cam = self.camera if camera is None else camera
        if not isinstance(cam, str):
            raise ValueError("a state clip names its camera preset; pass the preset's name")
        f = task_spec(scene.task).contact.shown_force(scene) if force is None else float(force)
        d = scene.data
        roots = weld_roots(scene.model)
        poses = np.concatenate([d.xpos[roots], d.xquat[roots]], axis=1).astype(np.float32)
        constants = {
            "task": scene.task,
            "camera": cam,
            "grid": _grid_header(grid),
            "goal_xy": None if goal_xy is None else [float(goal_xy[0]), float(goal_xy[1])],
            "desk_height": float(scene.desk_height),
            "overrides": world_overrides(scene),
        }
        return StateFrame(poses, f, nominal_force, _wiped_mask(grid), constants)

    def writer(self, spec_key: object = None, poster_index: int = 0) -> StateClipWriter:
        """A writer; clips are named by their bytes (`spec_key` and `poster_index` are
        the video writer's and mean nothing here)."""
        del spec_key, poster_index
        return StateClipWriter(self.fps)


class StateClipWriter:
    """Collects state frames; `finish()` encodes them into a `StateClip`."""

    def __init__(self, fps: int = STATE_FPS) -> None:
        self.fps = fps
        self.frames: list[StateFrame] = []
        self._closed = False

    def append(self, frame: StateFrame) -> None:
        if self._closed:
            raise RuntimeError("clip writer is already finished or aborted")
        self.frames.append(frame)

    def extend(self, frames: Iterable[StateFrame]) -> None:
        for f in frames:
            self.append(f)

    def finish(self) -> StateClip:
        if self._closed:
            raise RuntimeError("clip writer is already finished or aborted")
        self._closed = True
        if not self.frames:
            raise ValueError("a clip needs at least one frame, got 0")
        data = encode_state_clip(self.frames, self.fps)
        return StateClip(hashlib.sha256(data).hexdigest(), data, len(self.frames), self.fps)

    def abort(self) -> None:
        self._closed = True
        self.frames = []

    def __enter__(self) -> StateClipWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._closed:
            self.abort()


def encode_state_clip(frames: list[StateFrame], fps: int) -> bytes:
    """The wire bytes of `frames` (see the module docstring)."""
    first = frames[0].constants
    task = str(first["task"])
    fixed = {k: v for k, v in first.items() if k != "overrides"}
    changes: list[list[Any]] = []
    last = first["overrides"]
    for k, f in enumerate(frames):
        if {key: v for key, v in f.constants.items() if key != "overrides"} != fixed:
            raise ValueError(f"frame {k} changes what a clip keeps fixed: {f.constants}")
        if f.constants["overrides"] != last:
            last = f.constants["overrides"]
            changes.append([k, last])
    n_bodies = frames[0].poses.shape[0]
    header = {
        "format": "coachlab-state-clip",
        "v": FORMAT_VERSION,
        "manifest": manifest_digest(task),
        "task": task,
        "fps": fps,
        "frames": len(frames),
        "bodies": _manifest_roots(task),
        "camera": first["camera"],
        "grid": first["grid"],
        "goal_xy": first["goal_xy"],
        "desk_height": first["desk_height"],
        "overrides": first["overrides"],
        "override_changes": changes,
    }
    if len(header["bodies"]) != n_bodies:
        raise ValueError(f"frames have {n_bodies} bodies, the manifest {len(header['bodies'])}")
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    poses = np.stack([f.poses for f in frames]).astype("<f4")
    force = np.array([f.force for f in frames], dtype="<f4")
    nominal = np.array([math.nan if f.nominal is None else f.nominal for f in frames], "<f4")
    wiped = np.array([f.wiped for f in frames], dtype="<u4")
    blocks = (poses, force, nominal, wiped)
    return b"".join([MAGIC, struct.pack("<I", len(text)), text, *(b.tobytes() for b in blocks)])


@functools.cache
def _manifest_roots(task: str) -> list[int]:
    return weld_roots(reference_scene(task).model)


@dataclass(frozen=True)
class DecodedStateClip:
    header: dict[str, Any]
    poses: NDArray[np.float32]
    force: NDArray[np.float32]
    nominal: NDArray[np.float32]
    wiped: NDArray[np.uint32]


def decode_state_clip(data: bytes) -> DecodedStateClip:
    """Parse a state clip; ValueError saying what is wrong with a malformed one."""
    if len(data) < 8 or data[:4] != MAGIC:
        raise ValueError("not a state clip (bad magic)")
    (h,) = struct.unpack("<I", data[4:8])
    if h > MAX_HEADER or h % 4 or 8 + h > len(data):
        raise ValueError(f"state clip header of {h} bytes does not fit the clip")
    try:
        header = json.loads(data[8 : 8 + h])
    except ValueError as err:
        raise ValueError(f"state clip header is not JSON: {err}") from None
    if not isinstance(header, dict) or header.get("v") != FORMAT_VERSION:
        raise ValueError("state clip header has no known format version")
    n, bodies = header.get("frames"), header.get("bodies")
    if not isinstance(n, int) or not 0 < n <= MAX_FRAMES or not isinstance(bodies, list):
        raise ValueError("state clip header has no valid frame count or body list")
    nb = len(bodies)
    want = 8 + h + 4 * n * (7 * nb + 3)
    if len(data) != want:
        raise ValueError(f"state clip is {len(data)} bytes; its header says {want}")
    off = 8 + h
    poses = np.frombuffer(data, "<f4", n * nb * 7, off).reshape(n, nb, 7)
    off += 4 * n * nb * 7
    force = np.frombuffer(data, "<f4", n, off)
    nominal = np.frombuffer(data, "<f4", n, off + 4 * n)
    wiped = np.frombuffer(data, "<u4", n, off + 8 * n)
    return DecodedStateClip(header, poses, force, nominal, wiped)
