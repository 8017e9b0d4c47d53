"""Differential inverse kinematics for the tool tip: damped least squares.

The solver owns a scratch MjData so evaluating the target configuration never
disturbs the simulated state. It iterates the IK target q̄ itself (not the measured
q), so gravity droop or contact deflection of the real arm does not leak into q̄.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from core.control.linalg import cholesky_solve
from core.types import FloatArray


def orientation_error(R: FloatArray, R_des: FloatArray) -> FloatArray:
    """Small-angle rotation vector taking R to R_des (world frame)."""
    return np.asarray(
        0.5
        * (
            np.cross(R[:, 0], R_des[:, 0])
            + np.cross(R[:, 1], R_des[:, 1])
            + np.cross(R[:, 2], R_des[:, 2])
        )
    )


@numba.njit(cache=True)
def _dls_kernel(
    jacp: FloatArray,
    jacr: FloatArray,
    x: FloatArray,
    R: FloatArray,
    x_des: FloatArray,
    R_des: FloatArray,
    q: FloatArray,
    dof0: int,
    settings: FloatArray,
    work: FloatArray,
    q_out: FloatArray,
) -> float:
    """One damped-least-squares step dq = Jᵀ(JJᵀ + λ²I)⁻¹ err, clamped; returns |err|.

    err stacks the position error (m) and the weighted rotation error, so a pose
    counts as reached only when the tool also points the right way. settings holds
    (rotation weight, λ², max step); work is a (6 + 6 + 3, max(6, n)) scratch array.
    """
    n = q.shape[0]
    weight, damping2, max_step = settings[0], settings[1], settings[2]
    J = work[:6, :n]
    A = work[6:12, :6]
    err = work[12, :6]
    y = work[13, :6]
    dq = work[14, :n]
    for i in range(3):
        err[i] = x_des[i] - x[i]
    # Rotation part: 0.5 Σ_k R[:, k] x R_des[:, k], the readable `orientation_error`.
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 0.0
        for col in range(3):
            s += R[j, col] * R_des[k, col] - R[k, col] * R_des[j, col]
        err[3 + i] = weight * 0.5 * s
    for i in range(3):
        for col in range(n):
            J[i, col] = jacp[i, dof0 + col]
            J[3 + i, col] = weight * jacr[i, dof0 + col]
    for i in range(6):
        for j in range(i + 1):
            s = 0.0
            for col in range(n):
                s += J[i, col] * J[j, col]
            A[i, j] = s
        A[i, i] += damping2
    cholesky_solve(A, err, y)
    big = 0.0
    for col in range(n):
        s = 0.0
        for i in range(6):
            s += J[i, col] * y[i]
        dq[col] = s
        big = max(big, abs(s))
    scale = max_step / big if big > max_step else 1.0
    total = 0.0
    for i in range(6):
        total += err[i] ** 2
    for col in range(n):
        q_out[col] = q[col] + scale * dq[col]
    return np.sqrt(total)


class DampedLeastSquaresIK:
    """Joint targets for a Cartesian tool-tip pose, warm-started from the last solution."""

    def __init__(
        self,
        model: mujoco.MjModel,
        site_id: int,
        dof_slice: slice,
        qpos_slice: slice,
        damping: float = 1e-3,
        rotation_weight: float = 0.3,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = site_id
        self.dof_slice = dof_slice
        self.qpos_slice = qpos_slice
        self.damping2 = damping**2
        self.rotation_weight = rotation_weight
        self._settings = np.array([rotation_weight, damping**2, 0.2])
        n = dof_slice.stop - dof_slice.start
        self._work = np.zeros((15, max(6, n)))
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self.dof0 = int(dof_slice.start)
        self._site_x = self.data.site_xpos[site_id]
        self._site_R = self.data.site_xmat[site_id].reshape(3, 3)

    def forward(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Tool-tip position and rotation matrix at joint configuration q."""
        self.data.qpos[self.qpos_slice] = q
        mujoco.mj_kinematics(self.model, self.data)
        return (
            self.data.site_xpos[self.site_id].copy(),
            self.data.site_xmat[self.site_id].reshape(3, 3).copy(),
        )

    def step(
        self, q: FloatArray, x_des: FloatArray, R_des: FloatArray, max_step: float = 0.2
    ) -> tuple[FloatArray, float]:
        """One DLS iteration from q toward (x_des, R_des); returns (q_new, pose error)."""
        q_new = np.empty_like(q)
        err = self.step_into(q, x_des, R_des, q_new, max_step)
        return q_new, err

    def step_into(
        self,
        q: FloatArray,
        x_des: FloatArray,
        R_des: FloatArray,
        q_out: FloatArray,
        max_step: float = 0.2,
    ) -> float:
        """`step` writing into q_out (may alias q), for the allocation-free control loop."""
        d = self.data
        d.qpos[self.qpos_slice] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_jacSite(self.model, d, self._jacp, self._jacr, self.site_id)
        self._settings[2] = max_step
        return float(
            _dls_kernel(
                self._jacp,
                self._jacr,
                self._site_x,
                self._site_R,
                x_des,
                R_des,
                q,
                self.dof0,
                self._settings,
                self._work,
                q_out,
            )
        )

    def solve(
        self,
        q0: FloatArray,
        x_des: FloatArray,
        R_des: FloatArray,
        tol: float = 1e-5,
        max_iters: int = 200,
    ) -> tuple[FloatArray, float]:
        """Iterate to convergence; returns (q, final pose error: m, rotation weighted)."""
        q = q0.copy()
        err = np.inf
        for _ in range(max_iters):
            q, err = self.step(q, x_des, R_des)
            if err < tol:
                break
        x, R = self.forward(q)
        rot = self.rotation_weight * orientation_error(R, R_des)
        return q, float(np.sqrt(np.sum((x_des - x) ** 2) + np.sum(rot**2)))
