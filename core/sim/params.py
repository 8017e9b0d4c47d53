"""The environment parameters φ and their allowed ranges, checked in one place."""

from __future__ import annotations

import math
from collections.abc import Iterable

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


WORKSPACE_X = (0.30, 0.75)
"""Desk x range (m, world frame) the tool may be sent to: comfortably inside the arm's reach."""
WORKSPACE_Y = (-0.30, 0.30)
"""Desk y range (m, world frame) the tool may be sent to."""


def check_goal(xy: Iterable[float]) -> tuple[float, float]:
    """Return a desk goal as (x, y), or raise ValueError naming the range it left."""
    try:
        x, y = (float(v) for v in xy)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"goal={xy!r} must be two numbers (x, y) in metres") from exc
    (x_lo, x_hi), (y_lo, y_hi) = WORKSPACE_X, WORKSPACE_Y
    if not (math.isfinite(x) and math.isfinite(y)) or not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
        raise ValueError(
            f"goal=({x}, {y}) is out of reach: x must be in [{x_lo}, {x_hi}] m and "
            f"y in [{y_lo}, {y_hi}] m"
        )
    return x, y
