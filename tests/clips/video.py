"""Decoding a clip back into frames, to check what a viewer is shown."""

from __future__ import annotations

import imageio_ffmpeg
import numpy as np

from core.render.encode import Frame


def decoded_frames(path: object) -> list[Frame]:
    """The frames of an MP4, decoded (H x W x 3 uint8, RGB)."""
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]


def changed_fraction(a: Frame, b: Frame, threshold: int = 60) -> float:
    """The fraction of pixels whose RGB differs by more than `threshold` (beyond codec noise)."""
    return float((np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > threshold).mean())
