"""Fig 6: contact force of SPD position control alone vs admittance + SPD.

The same seeded random trajectories over the desk (top at 0.81 m) are run at each
desired tool height (0.60 ... 0.80 m, i.e. 1 to 21 cm *into* the desk), once with the
compliant target of Eq 7 (force-limited, approach speed bounded: `wipe_stack_config`)
and once with SPD tracking x_0 directly. The z force is the flange sensor's
bias-corrected reading, as in the paper. Mean and std are over the samples after the
descent; the max is over every sample of the run, first contact included.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from core.control.stack import ControlStack
from core.envs import SAFE_MAX_FORCE, wipe_stack_config
from core.sim.params import DESK_HEIGHT_DEFAULT, WORKSPACE_X, WORKSPACE_Y
from core.sim.scene import Scene
from core.types import FloatArray

DESIRED_HEIGHTS = (0.60, 0.62, 0.64, 0.66, 0.68, 0.70, 0.72, 0.74, 0.76, 0.78, 0.80)
TRAJECTORY_SEEDS = 3
"""Random trajectories per height (seeds seed, seed + 1, ...)."""
CONTROLLERS = ("spd", "admittance")


@dataclass(frozen=True)
class Fig6Config:
    """Trajectory and timing of the comparison."""

    duration: float = 8.0
    """Seconds of trajectory after the nominal descent, per run."""
    descent: float = 1.0
    """Seconds to lower x_0 from the start height to the desired height."""
    speed: float = 0.08
    """Speed of x_0 along the random polyline (m/s)."""
    n_waypoints: int = 8
    """Random waypoints of the polyline, drawn uniformly over the workspace."""
    start_clearance: float = 0.02
    """The tool starts at rest this far above the desk (m)."""


def random_trajectory(cfg: Fig6Config, rng: np.random.Generator, policy_dt: float) -> FloatArray:
    """xy of x_0 at each policy tick along a random polyline at constant speed."""
    waypoints = np.column_stack(
        (rng.uniform(*WORKSPACE_X, cfg.n_waypoints), rng.uniform(*WORKSPACE_Y, cfg.n_waypoints))
    )
    seg = np.diff(waypoints, axis=0)
    cum = np.concatenate(([0.0], np.cumsum(np.linalg.norm(seg, axis=1))))
    n_ticks = round((cfg.descent + cfg.duration) / policy_dt)
    s = np.minimum(np.arange(1, n_ticks + 1) * policy_dt * cfg.speed, cum[-1])
    return np.column_stack((np.interp(s, cum, waypoints[:, 0]), np.interp(s, cum, waypoints[:, 1])))


def run_one(
    xy: FloatArray, desired_height: float, use_admittance: bool, cfg: Fig6Config
) -> tuple[FloatArray, FloatArray]:
    """Fz samples (N, + = desk pushing up) at the admittance rate: (after the descent,
    the whole run including the descent and first contact)."""
    scene = Scene("wipe")
    scene.set_desk_height(DESK_HEIGHT_DEFAULT)
    stack_cfg = wipe_stack_config()
    stack_cfg.use_admittance = use_admittance
    stack = ControlStack(scene, stack_cfg)
    z_start = DESK_HEIGHT_DEFAULT + cfg.start_clearance
    stack.settle_to(np.array([xy[0, 0], xy[0, 1], z_start]))
    descent_ticks = round(cfg.descent / stack_cfg.policy_dt)
    samples: list[FloatArray] = []
    arrived: int | None = None
    for x, y in xy:
        k = len(samples)
        frac = min(1.0, (k + 1) / descent_ticks)
        z = z_start + frac * (desired_height - z_start)
        log = stack.tick(np.array([x, y, z]), log=True)
        assert log is not None
        samples.append(log.fz)
        # The descent ends once x_0 is at the desired height (the stack may bound its
        # speed, so deep targets take longer than `descent`).
        if arrived is None and k + 1 >= descent_ticks and stack.x0[2] <= desired_height + 1e-9:
            arrived = k + 1
    whole = np.concatenate(samples)
    if not np.isfinite(whole).all():
        raise RuntimeError("simulation diverged (non-finite force)")
    if arrived is None or arrived >= len(samples):
        raise RuntimeError(f"x_0 did not reach {desired_height} m before the trajectory ended")
    return np.concatenate(samples[arrived:]), whole


def run(out: Path, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Run both controllers at every desired height; write CSV, PNG and summary."""
    cfg = Fig6Config(duration=3.0, n_waypoints=4) if quick else Fig6Config()
    heights = (0.60, 0.70, 0.80) if quick else DESIRED_HEIGHTS
    seeds = [seed + i for i in range(1 if quick else TRAJECTORY_SEEDS)]
    dt = wipe_stack_config().policy_dt
    trajectories = [random_trajectory(cfg, np.random.default_rng(s), dt) for s in seeds]
    stats: dict[str, dict[str, list[float]]] = {
        c: {"mean_fz": [], "std_fz": [], "max_fz": []} for c in CONTROLLERS
    }
    rows = []
    jobs = [(h, c) for h in heights for c in CONTROLLERS]
    for height, controller in tqdm(jobs, desc="fig6", unit="run"):
        runs = [run_one(xy, height, controller == "admittance", cfg) for xy in trajectories]
        fz = np.abs(np.concatenate([after for after, _ in runs]))
        peak = max(float(np.abs(whole).max()) for _, whole in runs)
        stats[controller]["mean_fz"].append(float(fz.mean()))
        stats[controller]["std_fz"].append(float(fz.std()))
        stats[controller]["max_fz"].append(peak)
        rows.append(
            {
                "desired_height": height,
                "controller": controller,
                "mean_fz": fz.mean(),
                "std_fz": fz.std(),
                "max_fz": peak,
                "samples": fz.size,
            }
        )
    summary: dict[str, Any] = {
        "table_height": DESK_HEIGHT_DEFAULT,
        "desired_heights": list(heights),
        "trajectory_seeds": seeds,
        "spd": stats["spd"],
        "admittance": stats["admittance"],
        "safety_threshold": SAFE_MAX_FORCE,
        "quick": quick,
        "seed": seed,
        "trajectory_seconds": cfg.duration,
    }
    _write_csv(out / "fig6.csv", rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _plot(out / "fig6.png", summary)
    return summary


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _plot(path: Path, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heights = np.array(summary["desired_heights"])
    width = 0.4 * float(np.min(np.diff(heights))) if heights.size > 1 else 0.008
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for offset, key, label, color in (
        (-width / 2, "spd", "SPD position control", "#c0504d"),
        (width / 2, "admittance", "Admittance + SPD", "#4f81bd"),
    ):
        ax.bar(
            heights + offset,
            summary[key]["mean_fz"],
            width,
            yerr=summary[key]["std_fz"],
            capsize=3,
            label=label,
            color=color,
        )
    ax.axhline(summary["safety_threshold"], color="k", ls="--", lw=1, label="60 N safety limit")
    ax.set_xticks(heights, [f"{h:.2f}" for h in heights])
    ax.set_xlabel(f"desired tool height (m); table top at {summary['table_height']} m")
    ax.set_ylabel("|Fz| at the flange sensor (N), mean ± std")
    ax.set_title("Contact force along the same random trajectory")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
