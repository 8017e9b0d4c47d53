"""The finite candidate set Φ that the SI model predicts a distribution over (paper §4.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

_MATCH_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class CandidateSet:
    """A sorted, duplicate-free 1-D array of parameter candidates with a name and units.

    Discretising φ is the paper's answer to noisy preferences: a person only
    has to tell candidates apart, not estimate φ to full precision.
    """

    values: NDArray[np.float64]
    name: str
    units: str

    def __post_init__(self) -> None:
        arr = np.array(self.values, dtype=np.float64)
        if arr.ndim != 1 or arr.size < 2:
            raise ValueError(
                f"candidates for {self.name!r} must be a 1-D array of at least 2 values, "
                f"got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"candidates for {self.name!r} must be finite, got {arr.tolist()}")
        if np.any(np.diff(arr) <= 0.0):
            raise ValueError(
                f"candidates for {self.name!r} must be strictly increasing, got {arr.tolist()}"
            )
        arr.setflags(write=False)
        object.__setattr__(self, "values", arr)

    def __len__(self) -> int:
        return int(self.values.size)

    def __repr__(self) -> str:
        return f"CandidateSet({self.name!r}, {self.values.tolist()} {self.units})"

    def index_of(self, value: float) -> int:
        """Index of the candidate equal to `value` (within 1e-9); a near miss is a caller bug."""
        hits = np.flatnonzero(np.abs(self.values - float(value)) <= _MATCH_TOL)
        if hits.size != 1:
            raise ValueError(f"{value!r} {self.units} is not a candidate of {self!r}")
        return int(hits[0])

    def mean(self, dist: ArrayLike) -> float:
        """Expectation of a (K,) distribution over Φ: the SI model's point estimate."""
        return float(self._check(dist) @ self.values)

    def mode(self, dist: ArrayLike) -> float:
        """The candidate a (K,) distribution over Φ gives the most mass."""
        return float(self.values[int(np.argmax(self._check(dist)))])

    def cell(self, value: float) -> tuple[float, float]:
        """The φ closer to candidate `value` than to any other, within Φ's range: from the
        midpoint with its lower neighbour (or Φ's lowest value) to the one with its upper."""
        k, v = self.index_of(value), self.values
        lo = (v[k - 1] + v[k]) / 2 if k > 0 else v[0]
        hi = (v[k] + v[k + 1]) / 2 if k < len(v) - 1 else v[-1]
        return float(lo), float(hi)

    def _check(self, dist: ArrayLike) -> NDArray[np.float64]:
        d = np.asarray(dist, dtype=np.float64)
        if d.shape != self.values.shape:
            raise ValueError(
                f"distribution has shape {d.shape}, expected {self.values.shape} for {self.name!r}"
            )
        return d


def _grid(start: float, step: float, count: int) -> NDArray[np.float64]:
    # Rounded so that 0.76 + 3 * 0.01 is exactly the literal 0.79 a caller types.
    grid: NDArray[np.float64] = np.round(start + step * np.arange(count, dtype=np.float64), 10)
    return grid


def desk_heights() -> CandidateSet:
    """Desk heights 0.76..0.86 m in 1 cm steps (11 values) around the paper's 0.81 m table."""
    return CandidateSet(_grid(0.76, 0.01, 11), name="desk_height", units="m")


def cube_masses() -> CandidateSet:
    """Cube masses 0.1..1.0 kg in 0.1 kg steps (10 values) for the pushing task."""
    return CandidateSet(_grid(0.1, 0.1, 10), name="cube_mass", units="kg")
