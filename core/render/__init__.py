"""Frames -> clips: headless MuJoCo rendering (EGL), camera presets, legibility overlays.

`ClipRenderer` keeps one GL renderer per (model, size) and writes H.264 MP4 clips,
content-addressed and atomically, into a clip directory; `render_feedback_step` and
`render_preference_clips` film a planner step and N candidate-φ clips of one start
state with any low-level controller. Set MUJOCO_GL=egl before mujoco is imported.
"""

from core.render.camera import CAMERA_PRESETS, DEFAULT_CAMERA, CameraPreset
from core.render.clips import (
    ClipSummary,
    FeedbackStepClip,
    FeedbackStepOutcome,
    PreferenceClip,
    bind_phi,
    controller_act,
    render_feedback_step,
    render_preference_clips,
    reset_to,
)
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
    "ClipSummary",
    "ClipWriter",
    "FeedbackStepClip",
    "FeedbackStepOutcome",
    "GridDecor",
    "PreferenceClip",
    "bind_phi",
    "controller_act",
    "draw_force_bar",
    "force_band",
    "force_rgba",
    "render_feedback_step",
    "render_preference_clips",
    "reset_to",
]
