"""Contact made legible: a force-coloured tool and an on-screen force bar (numpy only).

At 320x240 the sponge is about a dozen pixels wide and, without shadows, whether it
touches the desk is hard to see. Two cues carry it instead: the tool is tinted by the
normal force (grey: no contact, green: in the safe band, red: too hard), and a
vertical bar on the right edge shows the force on a square-root scale with marks at
the band's ends (1 N, 60 N) and, when given, at the nominal press force.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE

Rgba = tuple[float, float, float, float]
Frame = NDArray[np.uint8]

NO_CONTACT_RGBA: Rgba = (0.55, 0.55, 0.58, 1.0)
IN_BAND_RGBA: Rgba = (0.15, 0.85, 0.25, 1.0)
UNSAFE_RGBA: Rgba = (0.95, 0.12, 0.10, 1.0)
BAR_FULL_SCALE = 80.0
"""Force (N) at the top of the force bar; more is drawn as a full, red bar."""


def force_band(force: float) -> str:
    """ "none" below CONTACT_MIN_FORCE, "safe" up to SAFE_MAX_FORCE, "unsafe" beyond."""
    if math.isnan(force) or force < CONTACT_MIN_FORCE:
        return "none"
    return "safe" if force <= SAFE_MAX_FORCE else "unsafe"


def force_rgba(force: float) -> Rgba:
    """The tool's tint for a normal force (N)."""
    return {"none": NO_CONTACT_RGBA, "safe": IN_BAND_RGBA, "unsafe": UNSAFE_RGBA}[force_band(force)]


def _bar_fraction(force: float) -> float:
    if not math.isfinite(force) or force <= 0.0:
        return 0.0
    return min(1.0, math.sqrt(force / BAR_FULL_SCALE))


def _rgb8(rgba: Rgba) -> NDArray[np.uint8]:
    return np.array([round(255 * c) for c in rgba[:3]], dtype=np.uint8)


def draw_force_bar(frame: Frame, force: float, nominal: float | None = None) -> Frame:
    """Draw the force bar into `frame` (H x W x 3 uint8, modified in place) and return it.

    The bar sits along the right edge, about a twentieth of the width wide and 80 %
    of the height tall; its fill height is sqrt(force / 80 N) and its colour the tool's.
    """
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be H x W x 3 uint8, got {frame.shape} {frame.dtype}")
    h, w = frame.shape[:2]
    bw = max(4, w // 28)
    x1 = w - max(3, w // 64)
    x0 = x1 - bw
    y0, y1 = h // 10, h - h // 10
    span = y1 - y0
    # Dark backdrop with a light frame, blended so the scene still shows through a bit.
    back = frame[y0 - 1 : y1 + 1, x0 - 1 : x1 + 1]
    back[...] = (back.astype(np.uint16) * 3 // 10).astype(np.uint8)
    frame[y0 - 1, x0 - 1 : x1 + 1] = 200
    frame[y1, x0 - 1 : x1 + 1] = 200
    frame[y0 - 1 : y1 + 1, x0 - 1] = 200
    frame[y0 - 1 : y1 + 1, x1] = 200
    fill = round(span * _bar_fraction(force))
    if fill > 0:
        frame[y1 - fill : y1, x0:x1] = _rgb8(force_rgba(force))

    def mark(value: float, colour: tuple[int, int, int], reach: int) -> None:
        y = y1 - round(span * _bar_fraction(value))
        y = min(max(y, y0), y1 - 1)
        frame[y, max(0, x0 - reach) : x1] = colour

    mark(CONTACT_MIN_FORCE, (255, 255, 255), 2)
    mark(SAFE_MAX_FORCE, (255, 80, 60), 3)
    if nominal is not None and nominal > 0:
        y = y1 - round(span * _bar_fraction(nominal))
        y = min(max(y, y0 + 2), y1 - 3)
        # A small triangle pointing at the bar: "press about this hard".
        for k in range(4):
            xs = max(0, x0 - 2 - k)
            frame[y - k : y + k + 1, xs] = (80, 200, 255)
        frame[y, x0:x1] = (80, 200, 255)
    return frame
