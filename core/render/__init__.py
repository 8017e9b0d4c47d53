"""Frames -> clips: headless MuJoCo rendering (EGL), camera presets, legibility overlays.

`ClipRenderer` keeps one GL renderer per (model, size) and writes H.264 MP4 clips,
content-addressed and atomically, into a clip directory. What is filmed is defined
once in `core.clips`. Set MUJOCO_GL=egl before mujoco is imported.
"""

from core.render.camera import CAMERA_PRESETS, DEFAULT_CAMERA, CameraPreset
from core.render.decor import GridDecor
from core.render.encode import Clip, ClipWriter
from core.render.overlay import draw_force_bar, force_band, force_rgba
from core.render.renderer import ClipRenderer

__all__ = [
    "CAMERA_PRESETS",
    "DEFAULT_CAMERA",
    "CameraPreset",
    "Clip",
    "ClipRenderer",
    "ClipWriter",
    "GridDecor",
    "draw_force_bar",
    "force_band",
    "force_rgba",
]
