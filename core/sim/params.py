"""The environment parameters φ and their allowed ranges, checked in one place."""

from __future__ import annotations

import math

DESK_HEIGHT_DEFAULT = 0.81
"""Table-top height used throughout the paper (m)."""
DESK_HEIGHT_RANGE = (0.6, 1.0)
"""Desk heights the scene accepts (m); the arm's base is mounted so all of these are reachable."""
CUBE_MASS_DEFAULT = 0.5
CUBE_MASS_RANGE = (0.0, 5.0)
"""Cube masses the scene accepts (kg): strictly positive, and light enough to push."""


def check_desk_height(height: float) -> float:
    """Return `height` as a float, or raise ValueError naming the parameter and range."""
    lo, hi = DESK_HEIGHT_RANGE
    value = float(height)
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ValueError(f"desk_height={height!r} m is outside the allowed range [{lo}, {hi}] m")
    return value


def check_cube_mass(mass: float) -> float:
    """Return `mass` as a float, or raise ValueError naming the parameter and range."""
    lo, hi = CUBE_MASS_RANGE
    value = float(mass)
    if not math.isfinite(value) or not lo < value <= hi:
        raise ValueError(f"cube_mass={mass!r} kg is outside the allowed range ({lo}, {hi}] kg")
    return value
