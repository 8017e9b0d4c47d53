"""Leak test: does anything in what SI sees carry φ before physics could reveal it?

Worlds with φ drawn from Φ's continuous range start from their seeded reset and the
controller runs believing the prior (as a session's own rollout does). Two kinds of
estimator are fitted on training worlds and scored on held-out worlds, against the
prior (the training worlds' mean φ):
- the first slice alone (ticks 0..h-1, SI's input);
- each single observation field over the ticks before the first contact of *any*
  world (the tool touching the desk or the cube), i.e. while no world's physics has
  yet shown anything that depends on φ.
A leak-free start gives each estimator no better error than the prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.policy.controller import LowLevelController
from core.sysid.slices import HISTORY, make_slices, slice_state
from core.tasks import candidates_for, make_env, task_spec
from core.types import FloatArray

MAX_PRE_CONTACT_TICKS = 10
"""At most this many ticks before the first contact go into a field's estimator."""
RIDGE = 1e-3
"""Ridge penalty of the linear estimators (on standardised features)."""


@dataclass(frozen=True)
class LeakReport:
    """Held-out mean absolute errors of the estimators and of the prior."""

    prior_mae: float
    first_slice_mae: float
    field_mae: dict[str, float]
    pre_contact_ticks: int
    train_worlds: int
    test_worlds: int

    def worst_ratio(self) -> float:
        """The smallest estimator error over the prior's (< 1: something beats the prior)."""
        errors = [self.first_slice_mae, *self.field_mae.values()]
        return min(errors) / self.prior_mae


def _episode(
    task: str, controller: LowLevelController, phi: float, seed: int, ticks: int
) -> tuple[FloatArray, FloatArray, int]:
    """Observations and actions of the first `ticks` ticks, and the first contact tick."""
    env = make_env(task)
    spec = task_spec(task)
    c = candidates_for(task)
    prior = float(c.values[len(c) // 2])
    obs, _ = env.reset(seed=seed, options=spec.reset_options(phi))
    observations, actions, first_contact = [], [], ticks
    for t in range(ticks):
        observations.append(obs)
        action = controller.action(env, obs, prior)
        actions.append(np.asarray(action, dtype=np.float64))
        obs, *_ = env.step(action)
        if first_contact == ticks and float(np.linalg.norm(env.scene.tool_contact_force())) > 0:
            first_contact = t
    env.close()
    return np.array(observations), np.array(actions), first_contact


def _ridge_mae(
    x_train: FloatArray, y_train: FloatArray, x_test: FloatArray, y_test: FloatArray
) -> float:
    mean, std = x_train.mean(axis=0), x_train.std(axis=0)
    std = np.where(std < 1e-12, 1.0, std)
    a, b = (x_train - mean) / std, (x_test - mean) / std
    y0 = float(y_train.mean())
    w = np.linalg.solve(a.T @ a + RIDGE * len(a) * np.eye(a.shape[1]), a.T @ (y_train - y0))
    return float(np.mean(np.abs(b @ w + y0 - y_test)))


def leak_test(
    task: str,
    controller: LowLevelController,
    train_worlds: int,
    test_worlds: int,
    seed: int,
    ticks: int = 40,
) -> LeakReport:
    """Fit the estimators on `train_worlds`, score them on `test_worlds` (other seeds)."""
    c = candidates_for(task)
    rng = np.random.default_rng(seed)
    n = train_worlds + test_worlds
    phis = rng.uniform(c.values[0], c.values[-1], n)
    runs = [_episode(task, controller, float(p), int(rng.integers(2**31)), ticks) for p in phis]
    pre = max(1, min(MAX_PRE_CONTACT_TICKS, min(first for *_, first in runs)))
    fields = task_spec(task).env_class.OBS
    tr, te = slice(0, train_worlds), slice(train_worlds, n)
    y = phis
    prior = float(np.mean(np.abs(y[te] - y[tr].mean())))
    first = np.array(
        [make_slices(slice_state(task, o[:HISTORY]), a[:HISTORY])[0] for o, a, _ in runs]
    )
    first_mae = _ridge_mae(first[tr], y[tr], first[te], y[te])
    field_mae = {}
    for name, sl in fields.items():
        x = np.array([o[:pre, sl].reshape(-1) for o, _, _ in runs])
        field_mae[name] = _ridge_mae(x[tr], y[tr], x[te], y[te])
    return LeakReport(prior, first_mae, field_mae, pre, train_worlds, test_worlds)
