"""Fig 4a: coverage per episode, hierarchical COACH vs pretrained (flat) COACH.

`coachlab experiment fig4a --out DIR [--quick] [--seed N]` writes DIR/fig4a.csv (one
row per method, teacher, seed and episode), DIR/fig4a.png and DIR/summary.json.
Both methods run the real control stack (WipeEnv: admittance + IK + SPD) on every
tick and are judged on the same 4 x 4 cell coverage, by the same simulated teacher.
"""

from __future__ import annotations

import csv
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.envs import SAFE_MAX_FORCE, WipeEnv
from core.planner.abstract_env import (
    AbstractEnv,
    AbstractEnvConfig,
    AbstractEpisodeMetrics,
    FeedbackTally,
    controller_by_name,
)
from core.planner.flat_baseline import FlatConfig, FlatEpisodeMetrics, FlatWipeTask, train_flat
from core.planner.hierarchical import HierarchicalConfig, train_hierarchical

TARGET_COVERAGE = 0.9


@dataclass(frozen=True)
class Fig4aConfig:
    """What one Fig 4a run covers."""

    episodes: int = 30
    """Training episodes per seed, for both methods."""
    seeds: int = 5
    """Seeds per method with the perfect teacher."""
    mistake_rates: tuple[float, ...] = (0.1, 0.3)
    """Teacher mistake rates ε also reported (extra summary keys)."""
    mistake_seeds: int = 5
    """Seeds per method for each mistake rate."""
    untrained_seeds: int = 5
    """Seeds of the reference: the same loop with COACH switched off (uniform π_abstract)."""
    flat_mistakes: bool = True
    """Also run the flat baseline at each mistake rate."""
    flat_alpha_sweep: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0)
    """COACH step sizes tried for the flat baseline (perfect teacher), to show α is fair."""
    sweep_seeds: int = 2
    """Seeds per α of the sweep."""
    workers: int = 2
    """Processes running seeds in parallel (1 runs everything in this process)."""
    controller: str = "auto"
    """Low-level controller: "auto" (π_actual if a checkpoint loads, else expert P)."""
    env: AbstractEnvConfig = field(default_factory=AbstractEnvConfig)
    """Grid and execution settings (4 x 4 by default)."""
    hierarchical: HierarchicalConfig = field(default_factory=HierarchicalConfig)
    """π_abstract + COACH settings (its `episodes` and `teacher` are set per run)."""
    flat: FlatConfig = field(default_factory=FlatConfig)
    """Pretrained-COACH settings (its `episodes` and `teacher` are set per run)."""


FULL = Fig4aConfig()
# --quick: the claims' direction in well under a minute (no mistake-rate runs).
QUICK = Fig4aConfig(
    episodes=12,
    seeds=2,
    mistake_rates=(),
    mistake_seeds=1,
    untrained_seeds=1,
    flat_mistakes=False,
    flat_alpha_sweep=(),
    controller="expert",
    flat=FlatConfig(eval_episodes=1),
)

_CSV_FIELDS = [
    "method",
    "teacher",
    "seed",
    "episode",
    "coverage",
    "revisits",
    "wall_bumps",
    "steps",
    "ticks",
    "mean_contact_force",
    "max_contact_force",
    "in_band_fraction",
    "feedback_positive",
    "feedback_negative",
    "feedback_total",
]


def _teacher_spec(mistake: float) -> str:
    return "perfect" if mistake == 0 else f"mistake:{mistake}"


def _curve(coverages: list[list[float]]) -> dict[str, list[float]]:
    c = np.asarray(coverages, dtype=float)
    return {
        "mean_coverage": [round(float(v), 4) for v in c.mean(0)],
        "std_coverage": [round(float(v), 4) for v in c.std(0)],
    }


def _metric_fields(m: AbstractEpisodeMetrics | FlatEpisodeMetrics) -> dict[str, Any]:
    return {k: v for k, v in m.as_dict().items() if k in _CSV_FIELDS}


def _tally_fields(t: FeedbackTally) -> dict[str, int]:
    return {
        "feedback_positive": t.positive,
        "feedback_negative": t.negative,
        "feedback_total": t.total,
    }


@dataclass(frozen=True)
class _Job:
    """One seed of one method under one teacher; `group` is its summary key."""

    group: str
    method: str  # "hierarchical", "hierarchical_untrained" or "pretrained_coach"
    mistake: float
    index: int
    master: int
    alpha: float | None = None  # a flat-baseline α of the sweep


@dataclass
class _Result:
    job: _Job
    coverage: list[float]
    steps: list[int]
    feedback_nonzero: list[int]
    start: float
    rows: list[dict[str, Any]]
    controller: str


# One simulation per process, reset per episode and shared by both methods.
_SIM: dict[str, Any] = {}


def _sim(cfg: Fig4aConfig) -> tuple[AbstractEnv, FlatWipeTask, str]:
    if not _SIM:
        torch.set_num_threads(1)
        controller, label = controller_by_name(cfg.controller)
        env = WipeEnv(max_steps=10**9)
        _SIM.update(aenv=AbstractEnv(controller, cfg.env, env=env), task=None, label=label)
        _SIM["task"] = FlatWipeTask(cfg.env, env=env)
    return _SIM["aenv"], _SIM["task"], _SIM["label"]


def _run_job(cfg: Fig4aConfig, job: _Job) -> _Result:
    aenv, task, label = _sim(cfg)
    teacher = _teacher_spec(job.mistake)
    base = {"method": job.method, "teacher": teacher, "seed": job.index}
    rows: list[dict[str, Any]] = []
    if job.method == "pretrained_coach":
        flat = cfg.flat if job.alpha is None else replace(cfg.flat, alpha=job.alpha)
        fcfg = replace(flat, episodes=cfg.episodes, teacher=teacher)
        rng = np.random.default_rng([job.master, 1, round(job.mistake * 1000), job.index])
        _, flog = train_flat(task, fcfg, seed=1000 * job.master + job.index, rng=rng)
        # Episode 0 rows: the pretrained policy before any feedback.
        for m in flog.pretrained:
            rows.append({**base, "episode": 0, **_metric_fields(m), "steps": m.events})
        for ep, (fm, tally) in enumerate(zip(flog.metrics, flog.feedback, strict=True)):
            rows.append(
                {**base, "episode": ep + 1, **_metric_fields(fm), "steps": fm.events}
                | _tally_fields(tally)
            )
        steps = [m.events for m in flog.metrics]
        return _Result(
            job, flog.coverage, steps, flog.feedback_nonzero, flog.pretrained_coverage, rows, label
        )
    learn = job.method == "hierarchical"
    hcfg = replace(cfg.hierarchical, episodes=cfg.episodes, teacher=teacher, learn=learn)
    rng = np.random.default_rng([job.master, 0, round(job.mistake * 1000), job.index])
    _, hlog = train_hierarchical(aenv, hcfg, rng)
    for ep, (hm, tally) in enumerate(zip(hlog.metrics, hlog.feedback, strict=True)):
        rows.append({**base, "episode": ep + 1, **_metric_fields(hm)} | _tally_fields(tally))
    steps = [m.steps for m in hlog.metrics]
    return _Result(job, hlog.coverage, steps, hlog.feedback_nonzero, 0.0, rows, label)


def _jobs(cfg: Fig4aConfig, seed: int) -> list[_Job]:
    """Every seed of every run; the slow flat-baseline runs first, for load balance."""
    jobs = [_Job("pretrained_coach", "pretrained_coach", 0.0, i, seed) for i in range(cfg.seeds)]
    for eps in cfg.mistake_rates if cfg.flat_mistakes else ():
        key = f"pretrained_coach_mistake_{eps}"
        jobs += [_Job(key, "pretrained_coach", eps, i, seed) for i in range(cfg.mistake_seeds)]
    for alpha in cfg.flat_alpha_sweep:
        key = f"sweep_{alpha}"
        jobs += [
            _Job(key, "pretrained_coach", 0.0, i, seed + 7919, alpha)
            for i in range(cfg.sweep_seeds)
        ]
    jobs += [_Job("hierarchical", "hierarchical", 0.0, i, seed) for i in range(cfg.seeds)]
    jobs += [
        _Job("hierarchical_untrained", "hierarchical_untrained", 0.0, i, seed + 104729)
        for i in range(cfg.untrained_seeds)
    ]
    for eps in cfg.mistake_rates:
        key = f"hierarchical_mistake_{eps}"
        jobs += [_Job(key, "hierarchical", eps, i, seed) for i in range(cfg.mistake_seeds)]
    return jobs


def _run_all(cfg: Fig4aConfig, jobs: list[_Job]) -> list[_Result]:
    if cfg.workers <= 1:
        return [_run_job(cfg, job) for job in jobs]
    ctx = multiprocessing.get_context("spawn")  # no forked MuJoCo/torch state
    with ProcessPoolExecutor(cfg.workers, mp_context=ctx) as pool:
        return list(pool.map(_run_job, [cfg] * len(jobs), jobs))


def _first_reaching(mean: list[float], target: float, window: int = 1) -> int | None:
    """1-based episode at which the seed-mean coverage, averaged over the last `window`
    episodes, first reaches `target` (window 1: a single episode's mean)."""
    for i in range(window - 1, len(mean)):
        if np.mean(mean[i - window + 1 : i + 1]) >= target:
            return i + 1
    return None


def _plot(path: Path, summary: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = summary["episodes"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4), sharey=True)
    for ax, suffix, title in (
        (axes[0], "", "perfect feedback"),
        (axes[1], "_mistake", "teacher mistakes"),
    ):
        keys = ["hierarchical", "hierarchical_untrained", "pretrained_coach"]
        if suffix:
            keys = [k for k in summary if "_mistake_" in k and isinstance(summary[k], dict)]
        for key in keys:
            mean = np.array(summary[key]["mean_coverage"])
            std = np.array(summary[key]["std_coverage"])
            (line,) = ax.plot(episodes, mean, label=key)
            ax.fill_between(episodes, mean - std, mean + std, alpha=0.2, color=line.get_color())
        if not suffix:
            start = summary["pretrained_coach_start"]["mean_coverage"]
            ax.axhline(start, ls=":", color="gray", label="pretrained start (no feedback)")
        ax.set_title(f"Fig 4a: {title}")
        ax.set_xlabel("episode")
        ax.set_ylim(0, 1.05)
        ax.grid(alpha=0.3)
        if keys:
            ax.legend(fontsize=8, loc="lower right")
        else:
            ax.text(0.5, 0.5, "no mistake-rate runs (--quick)", ha="center", transform=ax.transAxes)
    ax = axes[2]
    for key, verdicts in summary["mean_verdicts"].items():
        ax.plot(verdicts, summary[key]["mean_coverage"], marker=".", label=key)
    ax.axhline(TARGET_COVERAGE, ls=":", color="gray")
    ax.set_title("Fig 4a: perfect feedback, against verdicts")
    ax.set_xlabel("non-zero verdicts (cumulative, seed mean)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("fraction of cells wiped")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(out: Path, quick: bool = False, seed: int = 0, cfg: Fig4aConfig | None = None) -> dict:
    """Run Fig 4a, write DIR/fig4a.csv, DIR/fig4a.png, DIR/summary.json; return the summary."""
    torch.set_num_threads(1)
    cfg = cfg or (QUICK if quick else FULL)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results = _run_all(cfg, _jobs(cfg, seed))
    groups: dict[str, list[_Result]] = {}
    for r in results:
        groups.setdefault(r.job.group, []).append(r)
    rows = [row for r in results if not r.job.group.startswith("sweep_") for row in r.rows]

    def curve(key: str) -> dict[str, list[float]]:
        return _curve([r.coverage for r in groups[key]])

    h, f, u = curve("hierarchical"), curve("pretrained_coach"), curve("hierarchical_untrained")
    reach = _first_reaching(h["mean_coverage"], TARGET_COVERAGE)
    reach5 = _first_reaching(h["mean_coverage"], TARGET_COVERAGE, window=5)
    h_cum = np.cumsum([r.feedback_nonzero for r in groups["hierarchical"]], axis=1)
    f_starts = [r.start for r in groups["pretrained_coach"]]
    summary: dict[str, Any] = {
        "episodes": list(range(1, cfg.episodes + 1)),
        "hierarchical": h,
        "pretrained_coach": f,
        "feedback_count": {
            "hierarchical": round(float(h_cum[:, -1].mean()), 1),
            "pretrained_coach": round(
                float(np.mean([sum(r.feedback_nonzero) for r in groups["pretrained_coach"]])), 1
            ),
            "hierarchical_until_0.9": (
                None if reach is None else round(float(h_cum[:, reach - 1].mean()), 1)
            ),
            "hierarchical_episode_reaching_0.9": reach,
            "hierarchical_until_0.9_over_5_episodes": (
                None if reach5 is None else round(float(h_cum[:, reach5 - 1].mean()), 1)
            ),
            "hierarchical_episode_reaching_0.9_over_5_episodes": reach5,
            "note": "non-zero f per seed summed over its episodes, mean over seeds; "
            "'until_0.9' sums episodes 1..E, E the first episode whose seed-mean coverage "
            "(or its mean over that episode and the 4 before) is >= 0.9",
        },
        "hierarchical_untrained": u,
        "hierarchical_mean_steps": _mean_list([r.steps for r in groups["hierarchical"]]),
        "hierarchical_untrained_mean_steps": _mean_list(
            [r.steps for r in groups["hierarchical_untrained"]]
        ),
        "pretrained_coach_start": {
            "mean_coverage": round(float(np.mean(f_starts)), 4),
            "std_coverage": round(float(np.std(f_starts)), 4),
        },
    }
    # Seed-mean cumulative non-zero verdicts at each episode's end: the x-axis in verdicts.
    summary["mean_verdicts"] = {
        key: [
            round(float(v), 1)
            for v in np.cumsum([r.feedback_nonzero for r in groups[key]], axis=1).mean(axis=0)
        ]
        for key in ("hierarchical", "hierarchical_untrained", "pretrained_coach")
    }
    for eps in cfg.mistake_rates:
        summary[f"hierarchical_mistake_{eps}"] = curve(f"hierarchical_mistake_{eps}")
        if cfg.flat_mistakes:
            summary[f"pretrained_coach_mistake_{eps}"] = curve(f"pretrained_coach_mistake_{eps}")
    if cfg.flat_alpha_sweep:
        sweep: dict[str, dict[str, float]] = {}
        for alpha in cfg.flat_alpha_sweep:
            runs = groups[f"sweep_{alpha}"]
            c = np.asarray([r.coverage for r in runs])
            sweep[str(alpha)] = {
                "start_coverage": round(float(np.mean([r.start for r in runs])), 4),
                "first5_coverage": round(float(c[:, :5].mean()), 4),
                "last5_coverage": round(float(c[:, -5:].mean()), 4),
            }
        summary["pretrained_coach_alpha_sweep"] = sweep

    h_mean, f_mean = np.array(h["mean_coverage"]), np.array(f["mean_coverage"])
    f_start = summary["pretrained_coach_start"]["mean_coverage"]
    tail = min(5, cfg.episodes)
    wiping = [r for r in rows if r["ticks"] > 0]
    summary["claims"] = {
        "hierarchical_first5_coverage": round(float(h_mean[:tail].mean()), 4),
        "hierarchical_last5_coverage": round(float(h_mean[-tail:].mean()), 4),
        "hierarchical_reaches_0.9_within_30": reach is not None and reach <= 30,
        "hierarchical_reaches_0.9_over_5_episodes_within_30": reach5 is not None and reach5 <= 30,
        "hierarchical_untrained_coverage": round(float(np.mean(u["mean_coverage"])), 4),
        "pretrained_coach_start_coverage": f_start,
        "pretrained_coach_first5_coverage": round(float(f_mean[:tail].mean()), 4),
        "pretrained_coach_last5_coverage": round(float(f_mean[-tail:].mean()), 4),
        "pretrained_coach_below_hierarchical": bool(f_mean[-tail:].mean() < h_mean[-tail:].mean()),
        "pretrained_coach_improves": bool(f_mean[-tail:].mean() > f_start + 0.02),
        "max_contact_force": round(max(r["max_contact_force"] for r in wiping), 2),
        "min_in_band_fraction": round(min(r["in_band_fraction"] for r in wiping), 4),
        "safe_max_force": SAFE_MAX_FORCE,
    }
    summary["low_level_controller"] = results[0].controller
    summary["quick"] = quick
    summary["seed"] = seed
    summary["config"] = json.loads(json.dumps(asdict(cfg), default=str))
    summary["runtime_s"] = round(time.perf_counter() - t0, 1)

    with open(out / "fig4a.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=_CSV_FIELDS, restval=0)
        writer.writeheader()
        writer.writerows(rows)
    _plot(out / "fig4a.png", summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _mean_list(values: list[list[int]]) -> list[float]:
    return [round(float(v), 2) for v in np.mean(values, axis=0)]
