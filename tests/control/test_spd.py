"""SPD (Eq 5-6): closed form on one joint, stability where explicit PD fails, droop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from core.control.spd import SPDController, SPDGains, spd_torque

PENDULUM = """
<mujoco>
  <option timestep="{dt}" integrator="Euler" gravity="0 0 {g}"/>
  <worldbody>
    <body>
      <joint name="hinge" type="hinge" axis="0 1 0" armature="0"/>
      <inertial pos="0.5 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
  <actuator><motor joint="hinge" ctrlrange="-1e6 1e6"/></actuator>
</mujoco>
"""


def pendulum(dt: float, gravity: float = -9.81) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(PENDULUM.format(dt=dt, g=gravity))
    return model, mujoco.MjData(model)


def spd_step(model, data, ctl: SPDController, q_target: np.ndarray) -> float:
    mujoco.mj_step1(model, data)
    M = np.zeros((1, 1))
    mujoco.mj_fullM(model, data, M)
    tau = ctl.torque(M, data.qfrc_bias.copy(), data.qpos.copy(), data.qvel.copy(), q_target)
    data.ctrl[:] = tau
    mujoco.mj_step2(model, data)
    return float(tau[0])


def test_single_joint_matches_closed_form_eq6() -> None:
    dt, kp, kd = 0.002, 300.0, 20.0
    model, data = pendulum(dt)
    data.qpos[0], data.qvel[0] = 0.3, -0.7
    q_bar = np.array([1.1])
    gains = SPDGains(kp=np.array([kp]), kd=np.array([kd]))
    ctl = SPDController(gains, dt, np.array([1e6]), gravity_compensation=False)
    mujoco.mj_step1(model, data)
    M = np.zeros((1, 1))
    mujoco.mj_fullM(model, data, M)
    m, c = M[0, 0], data.qfrc_bias[0]
    q, qd = data.qpos[0], data.qvel[0]
    # Eq 6 and Eq 5 by hand for one degree of freedom.
    qdd = (-c - kp * (q + qd * dt - q_bar[0]) - kd * qd) / (m + kd * dt)
    tau = -kp * (q + qd * dt - q_bar[0]) - kd * (qd + qdd * dt)
    tau_fast = ctl.torque(M, data.qfrc_bias.copy(), data.qpos.copy(), data.qvel.copy(), q_bar)
    tau_ref = spd_torque(M, data.qfrc_bias, data.qpos, data.qvel, q_bar, gains.kp, gains.kd, dt)
    assert abs(tau_fast[0] - tau) < 1e-9
    assert abs(tau_ref[0] - tau) < 1e-9
    assert abs(ctl.qdd[0] - qdd) < 1e-9
    # The physics then realises exactly the acceleration SPD predicted.
    data.ctrl[:] = tau_fast
    mujoco.mj_step2(model, data)
    assert abs(data.qacc[0] - qdd) < 1e-9


def test_fast_controller_equals_reference_on_random_systems() -> None:
    rng = np.random.default_rng(3)
    gains = SPDGains()
    for _ in range(20):
        A = rng.normal(size=(6, 6))
        M = A @ A.T + np.eye(6)
        c, q, qd, qt = (rng.normal(size=6) for _ in range(4))
        limit = np.full(6, 50.0)
        ref = spd_torque(M, c, q, qd, qt, gains.kp, gains.kd, 0.002, torque_limit=limit)
        fast = SPDController(gains, 0.002, limit, gravity_compensation=False)
        np.testing.assert_allclose(fast.torque(M, c, q, qd, qt), ref, atol=1e-9)


def test_spd_settles_where_explicit_pd_diverges() -> None:
    # Stiff, heavily damped gains: explicit PD overshoots on the damping term
    # (kd·dt/I = 11.5 > 2, with I = 0.26) and blows up; SPD's implicit KdΔt absorbs it.
    dt, kp, kd = 0.01, 20000.0, 300.0
    q_bar = np.array([0.5])
    model, data = pendulum(dt, gravity=0.0)
    for _ in range(300):  # explicit PD: τ = -kp(q - q̄) - kd q̇
        data.ctrl[:] = -kp * (data.qpos - q_bar) - kd * data.qvel
        mujoco.mj_step(model, data)
    explicit_error = abs(data.qpos[0] - q_bar[0])
    model, data = pendulum(dt, gravity=0.0)
    ctl = SPDController(SPDGains(kp=np.array([kp]), kd=np.array([kd])), dt, np.array([1e6]), False)
    for _ in range(300):
        spd_step(model, data, ctl, q_bar)
    assert explicit_error > 1.0 or not np.isfinite(explicit_error)
    assert abs(data.qpos[0] - q_bar[0]) < 1e-4
    assert abs(data.qvel[0]) < 1e-3


@pytest.mark.parametrize("kp", [200.0, 800.0, 3200.0])
def test_gravity_droop_is_g_over_kp(kp: float) -> None:
    dt = 0.002
    model, data = pendulum(dt)
    ctl = SPDController(
        SPDGains(kp=np.array([kp]), kd=np.array([2 * np.sqrt(kp * 0.26)])),
        dt,
        np.array([1e6]),
        gravity_compensation=False,
    )
    q_bar = np.array([0.0])  # arm horizontal: gravity torque m·g·l = 4.905 Nm
    for _ in range(5000):
        spd_step(model, data, ctl, q_bar)
    mujoco.mj_forward(model, data)
    droop = data.qpos[0] - q_bar[0]
    g_q = data.qfrc_bias[0]  # the gravity torque at rest
    assert droop == pytest.approx(-g_q / kp, rel=0.02)


def test_gravity_compensation_removes_droop() -> None:
    dt = 0.002
    model, data = pendulum(dt)
    ctl = SPDController(
        SPDGains(kp=np.array([200.0]), kd=np.array([15.0])), dt, np.array([1e6]), True
    )
    for _ in range(3000):
        spd_step(model, data, ctl, np.array([0.2]))
    assert abs(data.qpos[0] - 0.2) < 1e-6


def test_torque_limit_and_shape_checks() -> None:
    gains = SPDGains(kp=np.array([1e5]), kd=np.array([10.0]))
    ctl = SPDController(gains, 0.002, np.array([3.0]), gravity_compensation=False)
    tau = ctl.torque(np.eye(1), np.zeros(1), np.zeros(1), np.zeros(1), np.array([1.0]))
    assert tau[0] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="shape"):
        spd_torque(
            np.eye(2),
            np.zeros(2),
            np.zeros(2),
            np.zeros(3),
            np.zeros(2),
            np.ones(2),
            np.ones(2),
            0.002,
        )
    with pytest.raises(ValueError, match="share one shape"):
        SPDController(SPDGains(kp=np.ones(2), kd=np.ones(3)), 0.002, np.ones(2))
