"""Stable proportional-derivative control (Tan, Liu and Turk 2011), paper Eq 5-6.

SPD evaluates the PD law at the next time step, so the accelerations it implies are
solved implicitly with M + Kd·Δt. That keeps it stable at gains where explicit PD at
the same Δt rings or diverges.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from core.control.linalg import cholesky_solve
from core.types import FloatArray


def spd_torque(
    M: FloatArray,
    c: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    q_target: FloatArray,
    kp: FloatArray,
    kd: FloatArray,
    dt: float,
    tau_ext: FloatArray | None = None,
    torque_limit: FloatArray | None = None,
) -> FloatArray:
    """Reference SPD torque, literally Eq 5 with q̈ from Eq 6.

    τ = -Kp(q + q̇Δt - q̄) - Kd(q̇ + q̈Δt),
    q̈ = (M + KdΔt)⁻¹(-c - Kp(q + q̇Δt - q̄) - Kd q̇ + τ_ext).
    M is the current-state mass matrix and c the bias (Coriolis + gravity) forces.
    """
    n = q.shape[0]
    for name, arr in (("qd", qd), ("q_target", q_target), ("c", c), ("kp", kp), ("kd", kd)):
        if arr.shape != (n,):
            raise ValueError(f"{name} has shape {arr.shape}, expected ({n},) like q")
    if M.shape != (n, n):
        raise ValueError(f"M has shape {M.shape}, expected ({n}, {n})")
    ext = np.zeros(n) if tau_ext is None else tau_ext
    p_term = kp * (q + qd * dt - q_target)
    qdd = np.linalg.solve(M + np.diag(kd) * dt, -c - p_term - kd * qd + ext)
    tau = -p_term - kd * (qd + qdd * dt)
    if torque_limit is not None:
        tau = np.clip(tau, -torque_limit, torque_limit)
    return np.asarray(tau)


@dataclass
class SPDGains:
    """Diagonal SPD gains for the arm's six joints."""

    kp: FloatArray = field(
        default_factory=lambda: np.array([4000.0, 4000.0, 4000.0, 600.0, 600.0, 600.0])
    )
    """Stiffness (Nm/rad); SPD tolerates stiff gains, the torque limits cap them."""
    kd: FloatArray = field(
        default_factory=lambda: np.array([300.0, 300.0, 300.0, 40.0, 40.0, 40.0])
    )
    """Damping (Nm·s/rad)."""


@numba.njit(cache=True)
def _spd_kernel(
    M: FloatArray,
    c: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    q_target: FloatArray,
    params: FloatArray,
    gravity_compensation: bool,
    work: FloatArray,
    tau: FloatArray,
) -> None:
    """Eq 5-6 for n joints in one compiled call: u, then Cholesky of M + KdΔt, then τ.

    params rows: Kp, KpΔt + Kd, KdΔt, torque limit. work is (n + 2, n): the matrix
    M + KdΔt, then u, then q̈. M may be the full nv x nv mass matrix; the arm's block
    is its leading n x n, since the arm is the first tree and nothing couples to it.
    """
    n = q.shape[0]
    A = work[:n]
    u = work[n]
    qdd = work[n + 1]
    kp, b, kd_dt, limit = params[0], params[1], params[2], params[3]
    rhs = np.empty(n)
    for i in range(n):
        u[i] = kp[i] * (q_target[i] - q[i]) - b[i] * qd[i]
        for j in range(i + 1):
            A[i, j] = M[i, j]
        A[i, i] += kd_dt[i]
        # With the feedforward, c cancels in the equation of motion, so Eq 6 sees
        # no bias force; without it, Eq 6 is used as written.
        rhs[i] = u[i] if gravity_compensation else u[i] - c[i]
    cholesky_solve(A, rhs, qdd)
    for i in range(n):
        t = u[i] - kd_dt[i] * qdd[i]
        if gravity_compensation:
            t += c[i]
        tau[i] = min(max(t, -limit[i]), limit[i])


class SPDController:
    """SPD for the physics loop: one compiled, allocation-free call per physics step.

    Rewrites Eq 5 as u = Kp(q̄ - q) - (KpΔt + Kd)q̇ (the explicit part) and
    τ = u - KdΔt·q̈ with q̈ from Eq 6; numerically identical to `spd_torque` (tested).
    `gravity_compensation` adds c to τ (what a real UR5e's controller does) and, as
    c then cancels in Eq 4, drops it from Eq 6; Eq 5 alone leaves the arm drooping
    by about g(q)/Kp.
    """

    def __init__(
        self,
        gains: SPDGains,
        dt: float,
        torque_limit: FloatArray,
        gravity_compensation: bool = True,
    ) -> None:
        n = gains.kp.shape[0]
        if gains.kd.shape != (n,) or torque_limit.shape != (n,):
            raise ValueError(
                f"kp {gains.kp.shape}, kd {gains.kd.shape} and torque_limit "
                f"{torque_limit.shape} must share one shape"
            )
        self.n = n
        self.dt = dt
        self.params = np.vstack(
            (gains.kp, gains.kp * dt + gains.kd, gains.kd * dt, torque_limit)
        ).astype(float)
        self.gravity_compensation = gravity_compensation
        self._work = np.zeros((n + 2, n))
        self.tau = np.zeros(n)

    @property
    def qdd(self) -> FloatArray:
        """The joint accelerations Eq 6 predicted at the last call."""
        return self._work[self.n + 1]

    def torque(
        self,
        M: FloatArray,
        c: FloatArray,
        q: FloatArray,
        qd: FloatArray,
        q_target: FloatArray,
    ) -> FloatArray:
        """SPD torque for the current state; returns an internal buffer (copy to keep).

        τ_ext of Eq 6 is zero here: the arm has no passive joint forces, and contact
        is what the controller must not anticipate.
        """
        _spd_kernel(
            M,
            c,
            q,
            qd,
            q_target,
            self.params,
            self.gravity_compensation,
            self._work,
            self.tau,
        )
        return self.tau

    def bind(
        self,
        M: FloatArray,
        c: FloatArray,
        q: FloatArray,
        qd: FloatArray,
        q_target: FloatArray,
        tau_out: FloatArray,
    ) -> Callable[[], None]:
        """A zero-argument SPD update over fixed buffers (MjData views), for the hot loop.

        Writing τ straight into `tau_out` (the ctrl view) saves a copy per step.
        """
        return functools.partial(
            _spd_kernel,
            M,
            c,
            q,
            qd,
            q_target,
            self.params,
            self.gravity_compensation,
            self._work,
            tau_out,
        )
