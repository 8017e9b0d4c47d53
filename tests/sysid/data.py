"""A tiny synthetic (slice, φ) dataset: learnable, but not trivially scaled."""

import numpy as np
from numpy.typing import NDArray

from core.tasks.candidates import CandidateSet, desk_heights

Data = tuple[NDArray[np.float64], NDArray[np.int64], CandidateSet]


def synthetic_slices(n: int = 660, seed: int = 0) -> Data:
    """x = φ times fixed scales plus 3 mm noise, and a constant column."""
    rng = np.random.default_rng(seed)
    phis = desk_heights()
    index = rng.integers(0, len(phis), size=n)
    phi = phis.values[index]
    scale = np.array([1.0, -2.0, 0.5, 3.0])
    x = phi[:, None] * scale + rng.normal(0.0, 0.003, size=(n, 4))
    x = np.hstack([x, np.full((n, 1), 7.0)])
    return x, index, phis
