"""The low-level control stack of Fig 2: trajectory -> admittance -> IK -> SPD -> torques.

Rates: the policy (or expert) sets the trajectory point x_0 at ~20 Hz; admittance
and IK run every `decimation` physics steps (100 Hz by default) on x_0 interpolated
linearly between policy ticks; SPD runs every 500 Hz physics step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numba
import numpy as np
from numpy.typing import NDArray

from core.control.admittance import AdmittanceController, AdmittanceGains
from core.control.ik import DampedLeastSquaresIK
from core.control.spd import SPDController, SPDGains
from core.sim.scene import Scene
from core.sim.ur5e import TORQUE_LIMITS
from core.types import FloatArray


@dataclass
class StackConfig:
    """How the stack is wired and how fast each layer runs."""

    spd: SPDGains = field(default_factory=SPDGains)
    """Joint-space SPD gains."""
    admittance: AdmittanceGains = field(default_factory=AdmittanceGains)
    """Cartesian admittance parameters (Eq 7)."""
    use_admittance: bool = True
    """False gives the Fig 6 baseline: SPD position control tracks x_0 directly."""
    gravity_compensation: bool = True
    """Add the bias forces c to the SPD torque, as the UR5e's own controller does."""
    policy_dt: float = 0.05
    """Period of one trajectory tick (s): the 20 Hz policy rate."""
    decimation: int = 5
    """Physics steps per admittance + IK update (5 -> 100 Hz at 500 Hz physics)."""
    ik_iterations: int = 1
    """DLS iterations per IK update; warm-starting makes one enough while tracking."""
    max_compliant_speed: float = float("inf")
    """Bound on x_0's speed along each admittance-compliant axis (m/s). A trajectory
    point driven into a rigid surface at speed v adds D_d·v to the contact force on top
    of the spring's (at most `AdmittanceGains.force_limit`), so bounding both bounds
    the force for any commanded depth and speed."""

    def __post_init__(self) -> None:
        if not self.max_compliant_speed > 0.0:
            raise ValueError(f"max_compliant_speed={self.max_compliant_speed} must be > 0")


@dataclass
class TickLog:
    """What one tick measured, sampled at the admittance rate."""

    fz: FloatArray
    """Bias-corrected z force on the tool from the flange sensor (N, + pushes up)."""
    contact_fz: FloatArray
    """z contact force on the tool summed over its contacts (N)."""


@numba.njit(cache=True)
def _tool_contact_fz(
    geom: NDArray[np.int32],
    frame: FloatArray,
    efc_address: NDArray[np.int32],
    dim: NDArray[np.int32],
    friction: FloatArray,
    efc_force: FloatArray,
    tool_geom: int,
    elliptic: bool,
) -> float:
    """z of `Scene.tool_contact_force()` in one compiled call (the per-update log).

    Decodes each tool contact's force as mj_contactForce does (frictionless, elliptic
    or pyramidal cone), rotates it to the world frame and sums the z components.
    """
    total = 0.0
    f = np.zeros(3)
    for i in range(geom.shape[0]):
        g1, g2 = geom[i, 0], geom[i, 1]
        if g1 != tool_geom and g2 != tool_geom:
            continue
        f[0] = 0.0
        f[1] = 0.0
        f[2] = 0.0
        adr, n = efc_address[i], dim[i]
        if adr >= 0:
            if n == 1:
                f[0] = efc_force[adr]
            elif elliptic:
                for j in range(min(n, 3)):
                    f[j] = efc_force[adr + j]
            else:
                for j in range(2 * (n - 1)):
                    f[0] += efc_force[adr + j]
                for j in range(min(n - 1, 2)):
                    pos, neg = efc_force[adr + 2 * j], efc_force[adr + 2 * j + 1]
                    f[j + 1] = (pos - neg) * friction[i, j]
        # World z of frame.T @ f: the contact frame's rows are normal and tangents.
        fz = frame[i, 2] * f[0] + frame[i, 5] * f[1] + frame[i, 8] * f[2]
        total += fz if g2 == tool_geom else -fz
    return total


class ControlStack:
    """Runs the stack on a `Scene`; `tick(x0)` advances one policy period."""

    def __init__(self, scene: Scene, config: StackConfig | None = None) -> None:
        self.scene = scene
        self.config = config or StackConfig()
        cfg = self.config
        m = scene.model
        self.dt = float(m.opt.timestep)
        self.steps_per_tick = round(cfg.policy_dt / self.dt)
        if self.steps_per_tick % cfg.decimation:
            raise ValueError(
                f"decimation={cfg.decimation} must divide the {self.steps_per_tick} "
                "physics steps of one policy tick"
            )
        self.spd = SPDController(cfg.spd, self.dt, TORQUE_LIMITS, cfg.gravity_compensation)
        self.admittance = AdmittanceController(cfg.admittance, self.dt * cfg.decimation)
        bounded = self.admittance.active & bool(np.isfinite(cfg.max_compliant_speed))
        self._speed_bound: FloatArray | None = (
            np.where(bounded, cfg.max_compliant_speed, np.inf)
            if cfg.use_admittance and bounded.any()
            else None
        )
        self.ik = DampedLeastSquaresIK(m, scene.tool_site, scene.dof_slice, scene.qpos_slice)
        self._M = np.zeros((m.nv, m.nv))
        # Views into MjData stay valid for the data's lifetime: build them once.
        d = scene.data
        self._q = d.qpos[scene.qpos_slice]
        self._qd = d.qvel[scene.dof_slice]
        self._c = d.qfrc_bias[scene.dof_slice]
        self._ctrl = d.ctrl[:6]
        self.q_target = np.zeros(6)
        self.x0 = np.zeros(3)
        self.x_des = np.zeros(3)
        self.R_des = scene.home_tool_xmat.copy()
        self._elliptic = int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_ELLIPTIC)
        self._spd_update = self.spd.bind(
            self._M, self._c, self._q, self._qd, self.q_target, self._ctrl
        )

    def reset(self) -> None:
        """Adopt the current (resting) arm state: tare the sensor, hold position.

        The tool keeps pointing straight down (the home orientation) throughout.
        """
        self.scene.zero_force_sensor()
        self.admittance.reset()
        self.q_target[:] = self.scene.q
        self.x0[:] = self.scene.tool_pos
        self.x_des[:] = self.x0

    def settle_to(self, x0: FloatArray, tol: float = 1e-5) -> float:
        """Teleport the arm to rest at the IK solution for x0 (for resets); returns error."""
        q, err = self.ik.solve(self.scene.q.copy(), x0, self.R_des, tol=tol)
        if err > 1e-3:
            raise ValueError(f"x0={np.round(x0, 4).tolist()} is out of reach (IK error {err:.3g})")
        self.scene.set_arm_state(q, np.zeros(6))
        self.reset()
        return err

    def physics_steps(self, n: int, ctrl_log: FloatArray | None = None, row: int = 0) -> None:
        """n 500 Hz steps: current-state M and c from mj_step1, SPD, then mj_step2.

        The hot loop of the stack: bound names, no allocation per step. `ctrl_log`
        (rows from `row` on) records the torques applied, for replaying the run.
        """
        m, d = self.scene.model, self.scene.data
        step1, step2, full_m = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_fullM
        M, spd_update, ctrl = self._M, self._spd_update, self._ctrl
        if ctrl_log is None:
            for _ in range(n):
                step1(m, d)
                full_m(m, d, M)
                spd_update()
                step2(m, d)
            return
        for i in range(n):
            step1(m, d)
            full_m(m, d, M)
            spd_update()
            ctrl_log[row + i] = ctrl
            step2(m, d)

    def tool_contact_fz(self) -> float:
        """`scene.tool_contact_force()[2]` without the per-contact Python loop."""
        d = self.scene.data
        if d.ncon == 0:
            return 0.0
        con = d.contact
        return float(
            _tool_contact_fz(
                con.geom,
                con.frame,
                con.efc_address,
                con.dim,
                con.friction,
                d.efc_force,
                self.scene.tool_geom,
                self._elliptic,
            )
        )

    def tick(
        self, x0_next: FloatArray, log: bool = False, ctrl_log: FloatArray | None = None
    ) -> TickLog | None:
        """Move the trajectory point to x0_next over one policy period.

        `ctrl_log`, if given, is a (steps_per_tick, 6) array that receives the torques.
        """
        cfg = self.config
        scene = self.scene
        n_updates = self.steps_per_tick // cfg.decimation
        x0_start = self.x0.copy()
        target = np.asarray(x0_next, dtype=float)
        if self._speed_bound is not None:
            step = self._speed_bound * cfg.policy_dt
            target = x0_start + np.clip(target - x0_start, -step, step)
        delta = (target - x0_start) / n_updates
        fz = np.zeros(n_updates) if log else None
        contact_fz = np.zeros(n_updates) if log else None
        q_target, x0, x_des = self.q_target, self.x0, self.x_des
        for k in range(n_updates):
            x0 += delta
            f_ext = scene.external_force()
            if cfg.use_admittance:
                np.add(x0, self.admittance.update(f_ext), out=x_des)
            else:
                x_des[:] = x0
            for _ in range(cfg.ik_iterations):
                self.ik.step_into(q_target, x_des, self.R_des, q_target)
            if fz is not None and contact_fz is not None:
                fz[k] = f_ext[2]
                contact_fz[k] = self.tool_contact_fz()
            self.physics_steps(cfg.decimation, ctrl_log, k * cfg.decimation)
        x0[:] = target
        if fz is None or contact_fz is None:
            return None
        return TickLog(fz=fz, contact_fz=contact_fz)
