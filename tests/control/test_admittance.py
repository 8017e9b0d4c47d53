"""Admittance (Eq 7) against SPD alone when pressing into the desk for 10 s."""

from __future__ import annotations

import numpy as np
import pytest

from core.control.admittance import AdmittanceController, AdmittanceGains
from core.control.stack import ControlStack
from core.envs import wipe_stack_config
from core.sim.scene import Scene
from core.sim.ur5e import TORQUE_LIMITS

DEPTH = 0.06
SECONDS = 10.0
RAMP_TICKS = 20  # lower x_0 into the desk over 1 s, as a trajectory would


def press(use_admittance: bool) -> tuple[np.ndarray, np.ndarray, ControlStack]:
    """Contact z force (N) and joint torques over 10 s of pressing DEPTH into the desk."""
    scene = Scene("wipe")
    cfg = wipe_stack_config()
    cfg.use_admittance = use_admittance
    stack = ControlStack(scene, cfg)
    h = scene.desk_height
    stack.settle_to(np.array([0.5, 0.05, h + 0.005]))
    forces, torques = [], []
    for k in range(round(SECONDS / cfg.policy_dt)):
        z = h + 0.005 - min(1.0, (k + 1) / RAMP_TICKS) * (DEPTH + 0.005)
        log = stack.tick(np.array([0.5, 0.05, z]), log=True)
        assert log is not None
        forces.append(log.contact_fz)
        torques.append(scene.data.ctrl.copy())
    return np.concatenate(forces), np.array(torques), stack


def test_admittance_force_tracks_stiffness_times_depth() -> None:
    fz, _, stack = press(use_admittance=True)
    assert np.isfinite(fz).all()
    k_z = stack.config.admittance.stiffness[2]
    steady = fz[len(fz) // 2 :]
    # The sponge's own compression takes a little of the depth: force slightly below K·δ.
    assert steady.mean() == pytest.approx(k_z * DEPTH, rel=0.2)
    assert steady.std() < 0.5
    assert fz.max() < 60.0


def test_spd_alone_drives_force_to_the_torque_limit() -> None:
    fz_adm, _, _ = press(use_admittance=True)
    fz, torques, _ = press(use_admittance=False)
    assert np.isfinite(fz).all() and np.isfinite(torques).all()
    assert fz[len(fz) // 2 :].mean() > 5 * fz_adm[len(fz_adm) // 2 :].mean()
    # At least one joint sits at its torque limit while pressing.
    saturated = np.isclose(np.abs(torques[-50:]), TORQUE_LIMITS, rtol=1e-6).any(axis=1)
    assert saturated.all()


def test_discrete_admittance_steady_state_and_free_decay() -> None:
    gains = AdmittanceGains(
        mass=np.array([2.0, 2.0, 2.0]),
        damping=np.array([120.0, 120.0, 120.0]),
        stiffness=np.array([np.inf, 300.0, 500.0]),
    )
    adm = AdmittanceController(gains, dt=0.01)
    for _ in range(2000):
        offset = adm.update(np.array([5.0, 6.0, 10.0]))
    # e = F / K_d on compliant axes; the rigid x axis never moves.
    np.testing.assert_allclose(offset, [0.0, 6.0 / 300.0, 10.0 / 500.0], atol=1e-9)
    for _ in range(2000):
        offset = adm.update(np.zeros(3))
    np.testing.assert_allclose(offset, 0.0, atol=1e-9)


def test_admittance_rejects_bad_gains_and_unstable_rates() -> None:
    with pytest.raises(ValueError, match="positive"):
        AdmittanceGains(mass=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match=r"shape"):
        AdmittanceGains(stiffness=np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="too stiff"):
        AdmittanceController(AdmittanceGains(stiffness=np.array([1e6, 1e6, 1e6])), dt=0.01)


def test_force_limit_saturates_the_spring_only_above_the_limit() -> None:
    def settle(force: float, limit: float) -> float:
        gains = AdmittanceGains(force_limit=limit)
        ctl = AdmittanceController(gains, 0.01)
        for _ in range(2000):
            e = ctl.update(np.array([0.0, 0.0, force]))
        return float(e[2])

    # Below the limit Eq 7 is unchanged: e = F / K.
    assert abs(settle(10.0, 30.0) - settle(10.0, float("inf"))) < 1e-9
    assert abs(settle(10.0, 30.0) - 10.0 / 500.0) < 1e-4
    # Above it the offset keeps yielding (20 s at (F - F_max) / D = 0.083 m/s).
    assert settle(40.0, 30.0) > 1.0
    with pytest.raises(ValueError, match="force_limit"):
        AdmittanceGains(force_limit=0.0)
