"""Camera presets for clips: free cameras posed in code, so the MJCF stays untouched.

A preset is an orbit pose (look-at point, distance, azimuth, elevation) turned into
an `mjvCamera` of type FREE. MuJoCo's azimuth is measured about +z from +x, so an
azimuth of 90° looks along +y (the camera sits on the -y side of the desk, to the
robot's right); a negative elevation looks down.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco


@dataclass(frozen=True)
class CameraPreset:
    """An orbit camera pose; `fovy` (degrees) overrides the model's free-camera fovy."""

    name: str
    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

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


CAMERA_PRESETS: dict[str, CameraPreset] = {
    # Feedback steps: from the robot's right, a little beyond the grid's far edge,
    # looking down 45°. The whole grid shows (wiped tiles, current and planned outlines),
    # the arm reads in near-profile, and its links stay off most of the cells.
    "desk": CameraPreset("desk", (0.45, 0.0, 0.83), distance=0.95, azimuth=105.0, elevation=-45.0),
    # Wipe preferences: side-on and low over the whole workspace, so the sponge
    # meeting (or lifting off, or digging into) the desk and the arm's bend read.
    "side": CameraPreset("side", (0.45, 0.0, 0.98), distance=1.3, azimuth=90.0, elevation=-14.0),
    # Push: higher, over the whole workspace, so cube and target both show.
    "push": CameraPreset("push", (0.52, 0.0, 0.83), distance=1.05, azimuth=105.0, elevation=-55.0),
    # Nearly top-down: the grid reads best, contact worst.
    "top": CameraPreset("top", (0.46, 0.0, 0.81), distance=1.25, azimuth=180.0, elevation=-80.0),
}
"""Named cameras; pass a name, a `CameraPreset`, or an MJCF camera name ("desk_cam")."""

DEFAULT_CAMERA = "desk"


CameraLike = str | CameraPreset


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
