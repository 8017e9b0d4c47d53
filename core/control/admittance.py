"""Cartesian admittance control, paper Eq 7.

M_d(ẍ_d - ẍ_0) + D_d(ẋ_d - ẋ_0) + K_d(x_d - x_0) = F_ext

The controller integrates the compliant offset e = x_d - x_0 with semi-implicit
Euler; the position-controlled plant (IK + SPD) then tracks x_d = x_0 + e. At
steady state e = F_ext / K_d: pressing a depth δ into a rigid desk settles where
the offset has eaten the depth, so the contact force stays near K_d·δ.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np
from numpy.typing import NDArray

from core.types import FloatArray


@dataclass
class AdmittanceGains:
    """Per-axis desired inertia, damping and stiffness; an axis with K_d = inf is rigid."""

    mass: FloatArray = field(default_factory=lambda: np.array([2.0, 2.0, 2.0]))
    """Desired inertia M_d (kg)."""
    damping: FloatArray = field(default_factory=lambda: np.array([120.0, 120.0, 120.0]))
    """Desired damping D_d (N·s/m); near critical for the stiffness below."""
    stiffness: FloatArray = field(default_factory=lambda: np.array([np.inf, np.inf, 500.0]))
    """Desired stiffness K_d (N/m); wiping is compliant on z only by default."""
    force_limit: float = float("inf")
    """Saturation F_max of the spring force K_d·e on each compliant axis (N); inf: plain
    Eq 7."""

    def __post_init__(self) -> None:
        if not self.force_limit > 0.0:
            raise ValueError(f"admittance force_limit={self.force_limit} must be positive")
        for name in ("mass", "damping", "stiffness"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (3,):
                raise ValueError(f"admittance {name} has shape {arr.shape}, expected (3,)")
            if (arr <= 0).any():
                raise ValueError(f"admittance {name}={arr.tolist()} must be positive")
            setattr(self, name, arr)


@numba.njit(cache=True)
def _admittance_kernel(
    f_ext: FloatArray,
    mass: FloatArray,
    damping: FloatArray,
    stiffness: FloatArray,
    active: NDArray[np.bool_],
    force_limit: float,
    dt: float,
    offset: FloatArray,
    offset_vel: FloatArray,
) -> None:
    """Semi-implicit Euler step of Eq 7 for the offset e, in place (one call per update)."""
    for i in range(3):
        if not active[i]:
            offset[i] = 0.0
            offset_vel[i] = 0.0
            continue
        spring = min(max(stiffness[i] * offset[i], -force_limit), force_limit)
        acc = (f_ext[i] - damping[i] * offset_vel[i] - spring) / mass[i]
        offset_vel[i] += dt * acc
        offset[i] += dt * offset_vel[i]


class AdmittanceController:
    """Discrete Eq 7 on the offset e = x_d - x_0, integrated at its own rate dt."""

    def __init__(self, gains: AdmittanceGains, dt: float) -> None:
        if dt <= 0:
            raise ValueError(f"dt={dt} must be positive")
        self.gains = gains
        self.dt = dt
        self.active = np.isfinite(gains.stiffness)
        self._k = np.where(self.active, gains.stiffness, 0.0)
        self.offset = np.zeros(3)
        self.offset_vel = np.zeros(3)
        self._check_stability()

    def _check_stability(self) -> None:
        # Semi-implicit Euler on a mass-spring-damper is stable while dt·ω < 2.
        omega = np.sqrt(self._k / self.gains.mass)
        if (omega * self.dt >= 2.0).any():
            raise ValueError(
                f"admittance stiffness {self.gains.stiffness.tolist()} is too stiff for "
                f"dt={self.dt}: need sqrt(K/M)·dt < 2"
            )

    def reset(self) -> None:
        self.offset[:] = 0.0
        self.offset_vel[:] = 0.0

    def update(self, f_ext: FloatArray) -> FloatArray:
        """Advance one step under the measured external force; returns e = x_d - x_0."""
        g = self.gains
        _admittance_kernel(
            f_ext,
            g.mass,
            g.damping,
            self._k,
            self.active,
            float(g.force_limit),
            self.dt,
            self.offset,
            self.offset_vel,
        )
        return self.offset
