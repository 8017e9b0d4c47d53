"""Feedback efficiency: coverage against the number of non-zero verdicts a person gives.

`coachlab experiment efficiency --out DIR [--quick]` writes DIR/summary.json,
DIR/efficiency.csv (one row per section, grid, variant, teacher, seed and episode)
and one PNG per grid (coverage against cumulative non-zero verdicts).

Sections of the summary sit side by side: `coach` (this module: COACH variants on
π_abstract, and the untrained planner) is filled here; a `sysid` section can be
added beside it by another runner (`SECTIONS`) without touching this one.

`coach.{grid}.{variant}.{teacher}` holds, over `eval_seeds`:
- `mean_coverage`: seed-mean coverage per episode; `mean_verdicts`: seed-mean
  cumulative non-zero verdicts at each episode's end (the x-axis of the PNGs);
- `verdicts_to_0_9`: the seed-mean cumulative verdicts at the end of the first episode
  from which the seed-mean coverage stays ≥ 0.9 to the last episode (None: never);
- `first_0_9_verdicts`: per seed, the cumulative verdicts at the end of the first
  episode with coverage ≥ 0.9 (None: never), and `frac_first_0_9_within_150`;
- `max_wall_run`: the longest run of consecutive wall bumps in any episode and seed.

The planner runs the grid world alone (`GridWorld`, exact: one verdict per step,
credited to it, as the server credits an answer to its query); the `executed` section
(full mode) repeats the 4 x 4 comparison with the expert P executing every step in
MuJoCo (`AbstractEnv`, no rendering).
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.humans.outcomes import StepOutcome
from core.humans.registry import make_feedback_teacher
from core.planner.coach import (
    COACH_VARIANTS,
    DEFAULT_ONLINE_VARIANT,
    UNTRAINED_ON_DESK_VARIANT,
    UNTRAINED_VARIANT,
    UNTRAINED_VARIANTS,
    CoachConfig,
    CoachLearner,
    online_variant,
)
from core.planner.grid import GridSpec, GridWorld, Move

TARGET = 0.9
WITHIN = 150
"""The verdict budget of the headline claim (coverage ≥ 0.9 within this many verdicts)."""

TEACHERS: dict[str, str] = {"perfect": "perfect", "wrong_0.2": "mistake:0.2"}
"""Summary key -> feedback teacher spec (`core.humans.make_feedback_teacher`)."""

UNTRAINED = UNTRAINED_VARIANT
UNTRAINED_ON_DESK = UNTRAINED_ON_DESK_VARIANT


@dataclass(frozen=True)
class EfficiencyConfig:
    """What one efficiency run covers."""

    grids: tuple[tuple[int, int], ...] = ((4, 4), (5, 5))
    variants: tuple[str, ...] = (
        UNTRAINED,
        UNTRAINED_ON_DESK,
        "coach",
        "coach_alpha_1",
        "natural",
        "features",
        "natural_features",
        "logit_bounded",
        "logit_features_bounded",
        "logit_features_bounded_replay",
        "logit_features_bounded_trace",
        "logit_features_bounded_on_desk",
    )
    """Names `variant` knows: `variants()` and the untrained references (the same loop,
    COACH off)."""
    teachers: tuple[str, ...] = ("perfect", "wrong_0.2")
    episodes: int = 12
    """Episodes per seed (each up to 3·R·C planner steps)."""
    eval_seeds: tuple[int, ...] = tuple(range(20))
    """Seeds the summary reports. Tuning used `TUNING_SEEDS`, never these."""
    executed: bool = True
    """Also run the 4 x 4 comparison with the expert executing each step in MuJoCo."""
    executed_seeds: tuple[int, ...] = tuple(range(5))
    executed_variants: tuple[str, ...] = (
        UNTRAINED,
        UNTRAINED_ON_DESK,
        "coach",
        DEFAULT_ONLINE_VARIANT,
    )


TUNING_SEEDS: tuple[int, ...] = tuple(range(1000, 1020))
"""Seeds `sweep()` tuned the variants' settings on (docs/planner.md); disjoint from eval."""

FULL = EfficiencyConfig()
QUICK = EfficiencyConfig(
    grids=((4, 4),),
    variants=(UNTRAINED, UNTRAINED_ON_DESK, "coach", DEFAULT_ONLINE_VARIANT),
    episodes=6,
    eval_seeds=tuple(range(6)),
    executed=False,
)


def variants() -> dict[str, CoachConfig]:
    """The COACH variants compared: core's named ones plus this figure's ablations."""
    out = dict(COACH_VARIANTS)
    base = "logit_features_bounded"
    out["coach_alpha_1"] = replace(COACH_VARIANTS["coach"], alpha=1.0)
    out["logit_bounded"] = replace(COACH_VARIANTS[base], features=False)
    out[f"{base}_replay"] = replace(COACH_VARIANTS[base], replay=4)
    out[f"{base}_trace"] = replace(COACH_VARIANTS[base], trace_decay=0.5)
    return out


def variant(name: str) -> tuple[CoachConfig, bool]:
    """The CoachConfig a compared name runs and whether COACH updates it: this figure's
    `variants()`, else core's `online_variant` (the untrained references)."""
    compared = variants()
    return (compared[name], True) if name in compared else online_variant(name)


@dataclass
class RunLog:
    """One seed's episodes."""

    coverage: list[float] = field(default_factory=list)
    verdicts: list[int] = field(default_factory=list)
    """Non-zero verdicts given in each episode."""
    wall_bumps: list[int] = field(default_factory=list)
    revisits: list[int] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)
    max_wall_run: int = 0

    @property
    def cumulative(self) -> list[int]:
        return [int(v) for v in np.cumsum(self.verdicts)]


def run_grid(
    rows: int,
    cols: int,
    cfg: CoachConfig,
    teacher: str,
    seed: int,
    episodes: int,
    learn: bool = True,
) -> RunLog:
    """COACH (cfg) on the R x C grid world with one verdict per step; `learn=False` runs
    cfg's policy untrained."""
    spec = GridSpec.for_desk(rows, cols)
    world = GridWorld(spec)
    rng = np.random.default_rng([seed, rows, cols])
    fb = make_feedback_teacher(TEACHERS.get(teacher, teacher))
    learner = CoachLearner(cfg.policy(world.n_states, rows, cols), cfg)
    log = RunLog()
    for _ in range(episodes):
        state = world.reset()
        learner.start_episode()
        nonzero = run = 0
        while not world.done:
            action = learner.policy.sample(state, rng)
            tr = world.step(Move(action))
            step = StepOutcome(tr.entered_unwiped, tr.revisit, tr.wall_bump, world.steps - 1)
            f = fb.feedback(step, rng)
            nonzero += f != 0
            run = run + 1 if tr.wall_bump else 0
            log.max_wall_run = max(log.max_wall_run, run)
            if learn:
                learner.update(state, action, f)
            state = world.state_index()
        m = world.metrics()
        log.coverage.append(m.coverage)
        log.verdicts.append(nonzero)
        log.wall_bumps.append(m.wall_bumps)
        log.revisits.append(m.revisits)
        log.steps.append(m.steps)
    return log


def stays_from(mean: list[float], target: float = TARGET) -> int | None:
    """The first episode index from which every later value is ≥ target (None: none)."""
    for i in range(len(mean)):
        if all(v >= target for v in mean[i:]):
            return i
    return None


def first_reaching(log: RunLog, target: float = TARGET) -> int | None:
    """Cumulative verdicts at the end of the first episode with coverage ≥ target."""
    cum = log.cumulative
    return next((cum[i] for i, c in enumerate(log.coverage) if c >= target), None)


def summarise(logs: list[RunLog]) -> dict[str, Any]:
    """The summary entry of one (grid, variant, teacher) over its seeds."""
    mean_cov = [float(np.mean(v)) for v in zip(*(lg.coverage for lg in logs), strict=True)]
    mean_cum = [float(np.mean(v)) for v in zip(*(lg.cumulative for lg in logs), strict=True)]
    first = [first_reaching(lg) for lg in logs]
    k = stays_from(mean_cov)
    return {
        "mean_coverage": mean_cov,
        "mean_verdicts": mean_cum,
        "verdicts_to_0_9": None if k is None else mean_cum[k],
        "first_0_9_verdicts": first,
        f"frac_first_0_9_within_{WITHIN}": float(
            np.mean([v is not None and v <= WITHIN for v in first])
        ),
        "coverage_after_150": _coverage_after(logs, WITHIN),
        "mean_coverage_all": float(np.mean([c for lg in logs for c in lg.coverage])),
        "mean_wall_bumps": [
            float(np.mean(v)) for v in zip(*(lg.wall_bumps for lg in logs), strict=True)
        ],
        "max_wall_run": max(lg.max_wall_run for lg in logs),
    }


def _coverage_after(logs: list[RunLog], verdicts: int) -> float | None:
    """Mean coverage of the episodes that begin after `verdicts` verdicts (all seeds)."""
    vals = [
        c
        for lg in logs
        for c, end, n in zip(lg.coverage, lg.cumulative, lg.verdicts, strict=True)
        if end - n >= verdicts
    ]
    return float(np.mean(vals)) if vals else None


def sweep(
    rows: int = 4,
    cols: int = 4,
    teacher: str = "perfect",
    seeds: tuple[int, ...] = TUNING_SEEDS,
    episodes: int = 12,
    configs: dict[str, CoachConfig] | None = None,
) -> dict[str, dict[str, Any]]:
    """The tuning runs (on `TUNING_SEEDS` by default): summary entries per config name."""
    configs = variants() if configs is None else configs
    return {
        name: summarise([run_grid(rows, cols, c, teacher, s, episodes) for s in seeds])
        for name, c in configs.items()
    }


# -- the figure ------------------------------------------------------------------------

SECTIONS: dict[str, Callable[[EfficiencyConfig, Path], dict[str, Any]]] = {}
"""Summary sections beside `coach` (e.g. a `sysid` one): name -> runner(cfg, out)."""

_CSV_FIELDS = [
    "section",
    "grid",
    "variant",
    "teacher",
    "seed",
    "episode",
    "coverage",
    "verdicts",
    "cumulative_verdicts",
    "wall_bumps",
    "revisits",
    "steps",
]


def grid_key(rows: int, cols: int) -> str:
    return f"{rows}x{cols}"


def _coach_section(
    cfg: EfficiencyConfig, rows_out: list[dict[str, Any]]
) -> dict[str, dict[str, dict[str, Any]]]:
    section: dict[str, dict[str, dict[str, Any]]] = {}
    for rows, cols in cfg.grids:
        g = grid_key(rows, cols)
        section[g] = {}
        for name in cfg.variants:
            section[g][name] = {}
            for teacher in cfg.teachers:
                coach, learn = variant(name)
                logs = [
                    run_grid(rows, cols, coach, teacher, s, cfg.episodes, learn)
                    for s in cfg.eval_seeds
                ]
                section[g][name][teacher] = summarise(logs)
                rows_out += _episode_rows("coach", g, name, teacher, cfg.eval_seeds, logs)
    return section


def run_executed(
    name: str, teacher: str, seed: int, episodes: int, rows: int = 4, cols: int = 4
) -> RunLog:
    """The same comparison with the expert P executing every planner step in MuJoCo."""
    from core.planner.abstract_env import AbstractEnv, AbstractEnvConfig, controller_by_name
    from core.planner.hierarchical import HierarchicalConfig, train_hierarchical

    coach, learn = variant(name)
    controller, _ = controller_by_name("expert")
    aenv = AbstractEnv(controller, AbstractEnvConfig(rows=rows, cols=cols))
    hcfg = HierarchicalConfig(
        episodes=episodes,
        coach=coach,
        teacher=TEACHERS.get(teacher, teacher),
        learn=learn,
    )
    _, log = train_hierarchical(aenv, hcfg, np.random.default_rng([seed, 7]))
    out = RunLog(
        coverage=log.coverage,
        verdicts=log.feedback_nonzero,
        wall_bumps=[m.wall_bumps for m in log.metrics],
        revisits=[m.revisits for m in log.metrics],
        steps=[m.steps for m in log.metrics],
    )
    out.max_wall_run = max(log.max_wall_runs, default=0)
    return out


def _executed_section(cfg: EfficiencyConfig, rows_out: list[dict[str, Any]]) -> dict[str, Any]:
    section: dict[str, Any] = {"grid": "4x4", "controller": "expert", "variants": {}}
    for name in cfg.executed_variants:
        section["variants"][name] = {}
        for teacher in cfg.teachers:
            logs = [run_executed(name, teacher, s, cfg.episodes) for s in cfg.executed_seeds]
            section["variants"][name][teacher] = summarise(logs)
            rows_out += _episode_rows("executed", "4x4", name, teacher, cfg.executed_seeds, logs)
    return section


def _episode_rows(
    section: str,
    grid: str,
    variant: str,
    teacher: str,
    seeds: Sequence[int],
    logs: Sequence[RunLog],
) -> list[dict[str, Any]]:
    """One CSV row per (seed, episode) of a variant's runs."""
    return [
        {
            "section": section,
            "grid": grid,
            "variant": variant,
            "teacher": teacher,
            "seed": seed,
            "episode": ep + 1,
            "coverage": lg.coverage[ep],
            "verdicts": lg.verdicts[ep],
            "cumulative_verdicts": cum,
            "wall_bumps": lg.wall_bumps[ep],
            "revisits": lg.revisits[ep],
            "steps": lg.steps[ep],
        }
        for seed, lg in zip(seeds, logs, strict=True)
        for ep, cum in enumerate(lg.cumulative)
    ]


def _plot(path: Path, grid: str, entries: dict[str, dict[str, Any]], x_max: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    teachers = sorted({t for v in entries.values() for t in v})
    fig, axes = plt.subplots(1, len(teachers), figsize=(6 * len(teachers), 4), sharey=True)
    axes = np.atleast_1d(axes)
    # One colour per variant (the default cycle has ten, and repeats them past that), the
    # default drawn thick and black so it stands out among a dozen lines.
    colours = [plt.get_cmap("tab20")(k) for k in range(20)]
    for ax, teacher in zip(axes, teachers, strict=True):
        for i, (name, by_teacher) in enumerate(entries.items()):
            e = by_teacher.get(teacher)
            if e is None:
                continue
            style = "--" if name in (*UNTRAINED_VARIANTS, "coach", "coach_alpha_1") else "-"
            default = name == DEFAULT_ONLINE_VARIANT
            ax.plot(
                e["mean_verdicts"],
                e["mean_coverage"],
                style,
                marker=".",
                color="black" if default else colours[(2 * i) % 20 + (i // 10) % 2],
                lw=2.6 if default else 1.2,
                label=f"{name} (default)" if default else name,
            )
        ax.axhline(TARGET, color="grey", lw=0.8, ls=":")
        ax.axvline(WITHIN, color="grey", lw=0.8, ls=":")
        ax.set_xlim(0, x_max)
        ax.set_title(f"{grid}, teacher {teacher}")
        ax.set_xlabel("non-zero verdicts (cumulative, seed mean)")
    axes[0].set_ylabel("coverage of the episode (seed mean)")
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(
    out: Path, quick: bool = False, seed: int = 0, cfg: EfficiencyConfig | None = None
) -> dict[str, Any]:
    """Write DIR/summary.json, DIR/efficiency.csv, DIR/efficiency_{grid}.png.

    `seed` offsets the evaluation seeds (0: seeds 0..19 in full mode).
    """
    cfg = cfg if cfg is not None else (QUICK if quick else FULL)
    if seed:
        cfg = replace(
            cfg,
            eval_seeds=tuple(s + seed for s in cfg.eval_seeds),
            executed_seeds=tuple(s + seed for s in cfg.executed_seeds),
        )
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    rows_out: list[dict[str, Any]] = []
    summary: dict[str, Any] = {
        "quick": quick,
        "eval_seeds": list(cfg.eval_seeds),
        "tuning_seeds": list(TUNING_SEEDS),
        "teachers": {t: TEACHERS[t] for t in cfg.teachers},
        "episodes": cfg.episodes,
        "default_online_variant": DEFAULT_ONLINE_VARIANT,
        "variants": {
            n: (None if n == UNTRAINED else _cfg_fields(variant(n)[0])) for n in cfg.variants
        },
        "coach": _coach_section(cfg, rows_out),
    }
    if cfg.executed:
        summary["executed"] = _executed_section(cfg, rows_out)
    for name, runner in SECTIONS.items():
        summary[name] = runner(cfg, out)
    from core.experiments.efficiency_sysid import section as sysid_section

    summary["sysid"] = sysid_section(out, quick, seed)  # core/experiments/efficiency_sysid.py
    summary["wall_s"] = time.perf_counter() - t0
    for g, entries in summary["coach"].items():
        x_max = (
            300.0
            if not quick
            else max(max(e["mean_verdicts"]) for v in entries.values() for e in v.values())
        )
        _plot(out / f"efficiency_{g}.png", g, entries, x_max)
    with open(out / "efficiency.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=_CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows_out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _cfg_fields(c: CoachConfig) -> dict[str, Any]:
    return {
        "alpha": c.alpha,
        "trace_decay": c.trace_decay,
        "natural": c.natural,
        "natural_clip": c.natural_clip,
        "features": c.features,
        "replay": c.replay,
        "bound": c.bound,
        "on_desk": c.on_desk,
    }
