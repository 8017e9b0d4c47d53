"""System-ID efficiency: held-out error against the number of answers, per query rule.

The `sysid` section of `coachlab experiment efficiency` (core/experiments/efficiency.py
calls `section`). Fig 5's protocol, reused through its helpers (`prepare_worlds`,
`run_sessions`): truths drawn from Φ's continuous range, SI's own slices from one
rollout believing the prior, the error scored on two fresh rollouts of the same world,
the nearest-candidate floor beside it. Every sampling rule sees the same worlds and
session seeds, the same budget of answers and the same update (Eq 2 / Eq 3 over the
shown candidates, `FinetuneConfig`'s defaults); only the choice of what to ask differs.

`summary["sysid"][task][sampling][teacher]`, sampling one of `uniform`, `belief`,
`infogain` (2-way queries, Eq 2) or the same with `_3way` (3 clips a query, Eq 3),
teacher `perfect` (the closest candidate wins) or `wrong_0.25` (the opposite, with 3
clips the farthest, a quarter of the time):
- `mean_error`: mean held-out |error| after 0, 1, …, `answers` answers;
- `std_error`, `floor` (mean nearest-candidate error of these sessions), `sessions`;
- `answers_to_floor`: the first answer count whose mean error is within `TOLERANCE`
  (1 mm, 0.03 kg) of the floor, None if none; `answers_to_floor_stays`: the first from
  which it stays there to the end.
Files: sysid_efficiency.csv (one row per task, rule, teacher, session, answer count),
efficiency_sysid_{task}.png.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.experiments.fig5 import TASK_LABEL, prepare_worlds, run_sessions
from core.experiments.sysid_common import pyplot, write_csv
from core.humans.preference import ClosestCandidateTeacher
from core.sysid.config import FinetuneConfig, Sampling

SAMPLINGS: tuple[Sampling, ...] = ("uniform", "belief", "infogain")
TEACHERS: dict[str, float] = {"perfect": 0.0, "wrong_0.25": 0.25}
"""Summary key -> wrong rate of the paper's faked human (`ClosestCandidateTeacher`)."""
TOLERANCE: dict[str, float] = {"wipe": 0.001, "push": 0.03}
"""How close to the floor counts as reaching it (m, kg)."""
TUNING_SEED = 1
"""Seed the query rule's settings were chosen on (docs/learning.md); the figure uses 0."""


@dataclass(frozen=True)
class SysidEfficiencyConfig:
    tasks: tuple[str, ...] = ("wipe", "push")
    samplings: tuple[Sampling, ...] = SAMPLINGS
    teachers: tuple[str, ...] = tuple(TEACHERS)
    n_ways: tuple[int, ...] = (2, 3)
    answers: int = 30
    sessions: int = 40
    """Sessions per task for 2-way queries."""
    sessions_3way: int = 10
    """3-way queries run on the first this many of the same sessions."""
    quick: bool = False


FULL = SysidEfficiencyConfig()
QUICK = SysidEfficiencyConfig(answers=12, sessions=6, sessions_3way=3, quick=True)


def sampling_key(sampling: str, n_way: int) -> str:
    return sampling if n_way == 2 else f"{sampling}_{n_way}way"


def first_within(mean: list[float], floor: float, tol: float, stays: bool = False) -> int | None:
    """First answer count with mean error ≤ floor + tol (stays: and at every later one)."""
    ok = [m <= floor + tol + 1e-12 for m in mean]
    for k in range(len(ok)):
        if ok[k] and (not stays or all(ok[k:])):
            return k
    return None


def section(out: Path, quick: bool = False, seed: int = 0) -> dict[str, Any]:
    """Run the comparison (seed 0 is the evaluation seed) and write its CSV and PNGs."""
    return run_config(out, QUICK if quick else FULL, seed)


def run_config(out: Path, cfg: SysidEfficiencyConfig, seed: int) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {}
    rows: list[list[Any]] = []
    setups: dict[str, Any] = {}
    for task in cfg.tasks:
        n_max = max(cfg.sessions, cfg.sessions_3way if 3 in cfg.n_ways else 0)
        w = prepare_worlds(task, cfg.quick, seed, n_max)
        setups[task] = w.setup
        result[task] = {}
        all_worlds = w.worlds
        for n_way in cfg.n_ways:
            n_sessions = cfg.sessions if n_way == 2 else cfg.sessions_3way
            w.worlds = all_worlds[:n_sessions]
            floor = float(np.mean([_floor(w.models.candidates.values, x.phi) for x in w.worlds]))
            for sampling in cfg.samplings:
                key = sampling_key(sampling, n_way)
                result[task][key] = {}
                fcfg = FinetuneConfig(sampling=sampling, num_shown=n_way)
                for teacher in cfg.teachers:
                    errs = run_sessions(
                        w, ClosestCandidateTeacher(TEACHERS[teacher]), cfg.answers, fcfg
                    )["heldout"]
                    mean = errs.mean(axis=0).round(6).tolist()
                    tol = TOLERANCE[task]
                    result[task][key][teacher] = {
                        "mean_error": mean,
                        "std_error": errs.std(axis=0).round(6).tolist(),
                        "floor": round(floor, 6),
                        "sessions": n_sessions,
                        "answers_to_floor": first_within(mean, floor, tol),
                        "answers_to_floor_stays": first_within(mean, floor, tol, stays=True),
                    }
                    rows += [
                        [task, n_way, sampling, teacher, j, k, float(errs[j, k])]
                        for j in range(errs.shape[0])
                        for k in range(errs.shape[1])
                    ]
        w.worlds = all_worlds
        w.env.close()
        _plot(out / f"efficiency_sysid_{task}.png", task, result[task], cfg)
    write_csv(
        out / "sysid_efficiency.csv",
        ["task", "n_way", "sampling", "teacher", "session", "answers", "abs_error"],
        rows,
    )
    result["config"] = {
        "quick": cfg.quick,
        "seed": seed,
        "tuning_seed": TUNING_SEED,
        "answers": cfg.answers,
        "sessions": cfg.sessions,
        "sessions_3way": cfg.sessions_3way,
        "tolerance": TOLERANCE,
        "teachers": {t: f"closest candidate, wrong rate {TEACHERS[t]}" for t in cfg.teachers},
        "update": "Eq 2 (2-way) / Eq 3 (3-way) over the shown candidates, FinetuneConfig "
        "defaults; error on 2 held-out rollouts of each world",
        "setups": setups,
    }
    return result


def _floor(values: np.ndarray, phi: float) -> float:
    return float(np.min(np.abs(np.asarray(values) - phi)))


def _plot(path: Path, task: str, entries: dict[str, Any], cfg: SysidEfficiencyConfig) -> None:
    plt = pyplot()
    label, units = TASK_LABEL[task]
    fig, axes = plt.subplots(
        len(cfg.n_ways), len(cfg.teachers), figsize=(5 * len(cfg.teachers), 3.4 * len(cfg.n_ways))
    )
    axes = np.atleast_2d(axes)
    for r, n_way in enumerate(cfg.n_ways):
        for c, teacher in enumerate(cfg.teachers):
            ax = axes[r, c]
            floor = None
            for sampling in cfg.samplings:
                e = entries[sampling_key(sampling, n_way)][teacher]
                floor = e["floor"]
                ax.plot(range(len(e["mean_error"])), e["mean_error"], label=sampling)
            if floor is not None:
                ax.axhline(floor, color="k", ls=":", lw=1, label="floor")
                ax.axhline(floor + TOLERANCE[task], color="grey", ls="--", lw=0.8)
            ax.set_title(f"{label}, {n_way}-way, teacher {teacher}", fontsize=9)
            ax.set_xlabel("answers")
            ax.set_ylabel(f"held-out |error| ({units})")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
