"""Arrays as bytes for the store's blob columns (npy format: dtype and shape kept)."""

from __future__ import annotations

import io

import numpy as np

from core.types import FloatArray


def npy_bytes(a: FloatArray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.asarray(a, dtype=np.float64))
    return buf.getvalue()


def npy_load(b: bytes) -> FloatArray:
    out: FloatArray = np.load(io.BytesIO(b))
    return out
