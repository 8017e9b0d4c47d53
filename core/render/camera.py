"""Camera presets for clips: free cameras posed in code, so the MJCF stays untouched.

A preset is an orbit pose (look-at point, distance, azimuth, elevation) turned into
an `mjvCamera` of type FREE. MuJoCo's azimuth is measured about +z from +x, so an
azimuth of 90° looks along +y (the camera sits on the -y side of the desk, to the
robot's right); a negative elevation looks down.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from core.sim.scene import Scene

InsetAnchor = Literal["tool", "target", "fixed"]


@dataclass(frozen=True)
class Inset:
    """A second view pasted into the frame's top-left corner, following a point of the
    scene (the tool tip: a wipe's contact; the push target: where the cube stops) or
    looking at a fixed one (the grid, from above).

    `width` is a fraction of the frame's width; the inset is 4:3 like the frame."""

    anchor: InsetAnchor
    offset: tuple[float, float, float]
    """Added to the anchor point to give the look-at point (m); the point itself for
    anchor "fixed"."""
    distance: float
    azimuth: float
    elevation: float
    width: float = 0.36
    xray: bool = False
    """Leave the arm's links out of this view (the tool tip stays), so nothing hides
    the cube and the target from above."""
    shadow: bool = False
    """Mark the desk straight below the tool (what a shadow shows): the gap between the
    tool and its mark is how far it hovers."""

    def __post_init__(self) -> None:
        if not 0.1 <= self.width <= 0.6:
            raise ValueError(f"inset width must be 0.1..0.6 of the frame, got {self.width}")

    def size(self, frame_width: int) -> tuple[int, int]:
        """(width, height) in pixels, both even (the inset has its own GL renderer)."""
        w = max(16, 2 * round(self.width * frame_width / 2))
        return w, max(16, 2 * round(w * 3 / 8))

    def mjv_camera(self, scene: Scene) -> mujoco.MjvCamera:
        d = scene.data
        if self.anchor == "fixed":
            point = np.zeros(3)
        else:
            point = d.site_xpos[scene.tool_site if self.anchor == "tool" else scene.target_site]
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = np.asarray(point) + np.asarray(self.offset)
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


@dataclass(frozen=True)
class CameraPreset:
    """An orbit camera pose; `fovy` (degrees) overrides the model's free-camera fovy."""

    name: str
    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float
    inset: Inset | None = None
    """A close view drawn into the frame's corner (None: the frame is this view alone)."""

    def __post_init__(self) -> None:
        if not self.distance > 0:
            raise ValueError(f"camera {self.name!r}: distance must be > 0 m, got {self.distance}")
        if not -90.0 <= self.elevation <= 90.0:
            raise ValueError(
                f"camera {self.name!r}: elevation must be in [-90, 90] degrees, "
                f"got {self.elevation}"
            )

    def mjv_camera(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat
        cam.distance = self.distance
        cam.azimuth = self.azimuth
        cam.elevation = self.elevation
        return cam


CONTACT_INSET = Inset(
    "tool", (0.0, 0.0, -0.015), distance=0.20, azimuth=90.0, elevation=-12.0, shadow=True
)
"""Wipe: low and side-on, following the sponge, with its shadow on the desk: contact is
the sponge sitting on its shadow, and a belief too high shows as a gap between them
(about 2 mm per pixel)."""
TARGET_INSET = Inset(
    "target", (0.0, 0.0, 0.0), distance=0.40, azimuth=90.0, elevation=-89.0, xray=True
)
"""Push: from straight above the target with the arm left out, where the cube comes to
rest against it (short of it, on it, past it), about 2.5 mm per pixel; +y is up."""

GRID_INSET = Inset(
    "fixed", (0.46, 0.0, 0.81), distance=0.52, azimuth=0.0, elevation=-89.0, width=0.42, xray=True
)
"""Feedback steps: the grid from straight above, drawn as the page draws it beside the
clip (the robot's side at the bottom, rows growing up, columns growing to the left),
with the arm left out so the sponge, the wiped cells and the planned cell all show."""

CAMERA_PRESETS: dict[str, CameraPreset] = {
    # Feedback steps: from the robot's right, a little beyond the grid's far edge,
    # looking down 45°: the arm reads in near-profile; the inset shows the grid as the
    # page does.
    "desk": CameraPreset(
        "desk", (0.45, 0.0, 0.83), distance=0.95, azimuth=105.0, elevation=-45.0, inset=GRID_INSET
    ),
    # Wipe preferences: side-on and low over the whole workspace, so the arm's bend and
    # the sponge's path read, with the contact inset close on the sponge.
    "side": CameraPreset(
        "side", (0.45, 0.0, 0.98), distance=1.3, azimuth=90.0, elevation=-14.0, inset=CONTACT_INSET
    ),
    # Push: higher, over the whole workspace, so cube and target both show; the inset
    # looks down on the target.
    "push": CameraPreset(
        "push",
        (0.52, 0.0, 0.83),
        distance=1.05,
        azimuth=105.0,
        elevation=-55.0,
        inset=TARGET_INSET,
    ),
    # Nearly top-down: the grid reads best, contact worst.
    "top": CameraPreset("top", (0.46, 0.0, 0.81), distance=1.25, azimuth=180.0, elevation=-80.0),
}
"""Named cameras; pass a name, a `CameraPreset`, or an MJCF camera name ("desk_cam")."""

DEFAULT_CAMERA = "desk"


CameraLike = str | CameraPreset


def camera_inset(camera: CameraLike) -> Inset | None:
    """The inset of a preset (by name or object); None for MJCF cameras."""
    preset = camera if isinstance(camera, CameraPreset) else CAMERA_PRESETS.get(camera)
    return None if preset is None else preset.inset


def resolve_camera(model: mujoco.MjModel, camera: CameraLike) -> mujoco.MjvCamera | str:
    """A preset name or object becomes a free mjvCamera; an MJCF camera name passes through."""
    if isinstance(camera, CameraPreset):
        return camera.mjv_camera()
    if camera in CAMERA_PRESETS:
        return CAMERA_PRESETS[camera].mjv_camera()
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0:
        return camera
    raise ValueError(
        f"camera={camera!r} is neither a preset {sorted(CAMERA_PRESETS)} nor a camera of the model"
    )
