"""Contact made legible: a force-coloured tool and a labelled force bar (numpy + PIL).

At 320x240 the sponge is about a dozen pixels wide and, without shadows, whether it
touches the desk is hard to see. Two cues carry it instead: the tool is tinted by the
normal force (grey: no contact, green: in the safe band, red: too hard), and a
vertical bar on the right edge shows the force on a square-root scale. The bar sits on
an opaque panel (so it reads the same over any scene), its backdrop is green over the
safe band [1 N, 60 N], and labelled marks show the band's ends and, when given, the
nominal press force ("aim"): a viewer reads "how hard, and how far from the aim"
without knowing the scale.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from core.envs import CONTACT_MIN_FORCE, SAFE_MAX_FORCE

Rgba = tuple[float, float, float, float]
Frame = NDArray[np.uint8]

NO_CONTACT_RGBA: Rgba = (0.55, 0.55, 0.58, 1.0)
IN_BAND_RGBA: Rgba = (0.15, 0.85, 0.25, 1.0)
UNSAFE_RGBA: Rgba = (0.95, 0.12, 0.10, 1.0)
BAR_FULL_SCALE = 80.0
"""Force (N) at the top of the force bar; more is drawn as a full, red bar."""
PANEL_RGB = (24, 24, 28)
BAND_RGB = (28, 72, 36)
"""The bar's backdrop over the safe band: dark green, so the band reads as a zone."""
FRAME_RGB = 200
WHITE, RED, CYAN = (255, 255, 255), (255, 80, 60), (80, 200, 255)
"""Mark colours: the band's floor (1 N), its ceiling (60 N), the nominal press (aim)."""
INSET_BORDER = (250, 210, 40)
"""The frame around a close inset view (`core.render.camera.Inset`): amber, a colour no
scene shows, so the inset reads as a separate picture."""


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


@functools.lru_cache(maxsize=64)
def _label(text: str, size: int, rgb: tuple[int, int, int]) -> NDArray[np.uint8]:
    """A text sprite, (h, w, 4) RGBA, rendered once per (text, size, colour)."""
    font = ImageFont.load_default(size=size)
    left, top, right, bottom = (int(v) for v in font.getbbox(text))
    img = Image.new("RGBA", (right - left + 1, bottom - top + 1), (0, 0, 0, 0))
    ImageDraw.Draw(img).text((-left, -top), text, font=font, fill=(*rgb, 255))
    sprite = np.asarray(img, dtype=np.uint8)
    sprite.flags.writeable = False
    return sprite


def _blit_right(frame: Frame, sprite: NDArray[np.uint8], right: int, mid_y: int) -> None:
    """Alpha-blend `sprite` with its right edge at column `right`, centred on `mid_y`."""
    h, w = sprite.shape[:2]
    y0 = min(max(0, mid_y - h // 2), frame.shape[0] - h)
    x0 = max(0, right - w)
    sprite = sprite[:, w - (right - x0) :]
    alpha = sprite[..., 3:4].astype(np.uint16)
    region = frame[y0 : y0 + h, x0:right]
    region[...] = ((sprite[..., :3] * alpha + region * (255 - alpha)) // 255).astype(np.uint8)


def bar_row(force: float, y1: int, span: int) -> int:
    """The row of `force` on a bar whose zero is row `y1` and full scale `span` rows up."""
    return y1 - round(span * _bar_fraction(force))


def draw_force_bar(frame: Frame, force: float, nominal: float | None = None) -> Frame:
    """Draw the force bar into `frame` (H x W x 3 uint8, modified in place) and return it.

    The bar sits along the right edge, about a twentieth of the width wide and 80 %
    of the height tall, on a panel that holds its labels; its fill height is
    sqrt(force / 80 N) and its colour the tool's.
    """
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"frame must be H x W x 3 uint8, got {frame.shape} {frame.dtype}")
    h, w = frame.shape[:2]
    bw = max(4, w // 28)
    x1 = w - max(3, w // 64)
    x0 = x1 - bw
    y0, y1 = h // 10, h - h // 10
    span = y1 - y0
    text = max(8, h // 24)
    frame[max(0, y0 - text) : min(h, y1 + 4), max(0, x0 - 5 - 3 * text) :] = PANEL_RGB
    frame[y0:y1, x0:x1] = PANEL_RGB
    band_lo, band_hi = bar_row(CONTACT_MIN_FORCE, y1, span), bar_row(SAFE_MAX_FORCE, y1, span)
    frame[band_hi:band_lo, x0:x1] = BAND_RGB
    frame[y0 - 1, x0 - 1 : x1 + 1] = FRAME_RGB
    frame[y1, x0 - 1 : x1 + 1] = FRAME_RGB
    frame[y0 - 1 : y1 + 1, x0 - 1] = FRAME_RGB
    frame[y0 - 1 : y1 + 1, x1] = FRAME_RGB
    fill = round(span * _bar_fraction(force))
    if fill > 0:
        frame[y1 - fill : y1, x0:x1] = _rgb8(force_rgba(force))

    def mark(value: float, colour: tuple[int, int, int], label: str) -> None:
        y = min(max(bar_row(value, y1, span), y0), y1 - 1)
        frame[y, max(0, x0 - 4) : x1] = colour
        _blit_right(frame, _label(label, text, colour), x0 - 5, y)

    mark(CONTACT_MIN_FORCE, WHITE, "1 N")
    mark(SAFE_MAX_FORCE, RED, "60 N")
    if nominal is not None and nominal > 0:
        y = min(max(bar_row(nominal, y1, span), y0 + 2), y1 - 3)
        # A small triangle pointing at the bar: "press about this hard".
        for k in range(4):
            frame[y - k : y + k + 1, max(0, x0 - 2 - k)] = CYAN
        frame[y, x0:x1] = CYAN
        _blit_right(frame, _label("aim", text, CYAN), x0 - 7, y)
    return frame
