"""Held-out evaluation of π_actual against the expert P it imitates (issue 3, Must show).

Both run from the same reset (seed, φ, goal) and are given the true φ. The
headline number is the policy's success rate on the episodes where P succeeds;
Wipe also reports how much of the contact time the force stays in the safe band.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from core.envs import TaskEnv
from core.policy.controller import ExpertController, LowLevelController
from core.tasks import make_env, phi_range, task_spec
from core.types import check_task


@dataclass(frozen=True)
class EpisodeStats:
    """One rollout's outcome."""

    success: bool
    steps: int
    contact_samples: float
    in_band_samples: float
    samples_after_contact: float
    final_distance: float


def rollout(
    env: TaskEnv, controller: LowLevelController, seed: int, phi: float, cond_phi: float
) -> EpisodeStats:
    """Run one episode of `controller` believing `cond_phi` in an env whose φ is `phi`."""
    spec = task_spec(env.task)
    obs, info = env.reset(seed=seed, options=spec.reset_options(phi))
    contact = in_band = after = 0.0
    touched = False
    steps = 0
    for steps in range(1, env.max_steps + 1):  # noqa: B007
        obs, _, terminated, truncated, info = env.step(controller.action(env, obs, cond_phi))
        if spec.contact.presses:
            touched = touched or info["contact_fraction"] > 0
            contact += info["contact_fraction"]
            in_band += info["in_band_fraction"]
            after += 1.0 if touched else 0.0
        if terminated or truncated:
            break
    dist = info[spec.distance_key]
    return EpisodeStats(bool(info["is_success"]), steps, contact, in_band, after, float(dist))


def evaluate_policy(
    task: str, controller: LowLevelController, episodes: int, seed: int = 10_000
) -> dict[str, Any]:
    """Compare `controller` with P on `episodes` held-out resets (true φ given to both).

    Keys: expert_success_rate, policy_success_rate, policy_success_given_expert
    (the Must-show figure), and for wipe in_band_of_contact (in-band samples /
    samples with Fz >= 1 N) and in_band_after_first_contact (in-band samples /
    all samples once the sponge first touched: losing contact counts against it).
    """
    t = check_task(task)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    rng = np.random.default_rng(seed)
    lo, hi = phi_range(t)
    env = make_env(t)
    expert: list[EpisodeStats] = []
    learned: list[EpisodeStats] = []
    for _ in range(episodes):
        s, phi = int(rng.integers(2**31 - 1)), float(rng.uniform(lo, hi))
        expert.append(rollout(env, ExpertController(), s, phi, phi))
        learned.append(rollout(env, controller, s, phi, phi))
    env.close()
    ok_expert = np.array([e.success for e in expert])
    ok_policy = np.array([e.success for e in learned])
    out: dict[str, Any] = {
        "task": t,
        "episodes": episodes,
        "seed": seed,
        "expert_success_rate": float(ok_expert.mean()),
        "policy_success_rate": float(ok_policy.mean()),
        "policy_success_given_expert": float(ok_policy[ok_expert].mean())
        if ok_expert.any()
        else float("nan"),
        "policy_mean_final_distance": float(np.mean([e.final_distance for e in learned])),
        "expert_mean_final_distance": float(np.mean([e.final_distance for e in expert])),
    }
    if task_spec(t).contact.presses:
        contact = sum(e.contact_samples for e in learned)
        band = sum(e.in_band_samples for e in learned)
        after = sum(e.samples_after_contact for e in learned)
        out["in_band_of_contact"] = band / contact if contact > 0 else float("nan")
        out["in_band_after_first_contact"] = band / after if after > 0 else float("nan")
        e_band = sum(e.in_band_samples for e in expert)
        e_after = sum(e.samples_after_contact for e in expert)
        out["expert_in_band_after_first_contact"] = e_band / e_after if e_after else float("nan")
    return out


def episode_dicts(stats: list[EpisodeStats]) -> list[dict[str, Any]]:
    return [asdict(s) for s in stats]
