"""Fig 5: SI's estimation error over preference steps, desk height and cube mass.

For each task and wrong-preference level w ∈ {0, 0.25, 0.5, 0.75, 1}, several sessions
with a true φ drawn from the continuous range Φ covers: the session's own slices come
from one rollout of the controller believing the prior (the middle of Φ) and two more
rollouts of the same world (fresh seeds) are held out; then Alg 2 runs `steps`
preference steps and we record SI's error after every step (step 0 = pretrained SI) on
the held-out rollouts (`mean_error`, the headline: the estimate `anchored_estimate`,
the pretrained SI's physics estimate placed inside the candidates' cells the current
belief weighs), on the own slices (`own_mean_error`) and as the distribution's mean and mode
(`distribution_mean_error`, `mode_mean_error`). `floor` is the mean
nearest-candidate error. Every level sees the same sessions (true φ, slices, seeds), so
the curves differ only by the teacher: the paper's faked human by default ("perfect",
the closest candidate, answering the opposite with probability w), or the
visible-outcome teacher ("visible", which judges the clips, mistake rate w).

Outputs: fig5.csv (task, wrong, session, step, error, own error), fig5a..d.png as in
the paper ((a) desk height with perfect preferences, (b) desk height at all levels,
(c)/(d) the same for cube mass) and summary.json.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.envs import TaskEnv
from core.experiments.pixel_films import FilmingPixelTeacher, server_films
from core.experiments.sysid_common import (
    SessionWorld,
    SysidModels,
    draw_truths,
    experiment_models,
    make_world,
    pyplot,
    score,
    write_csv,
    write_summary,
)
from core.humans.base import PreferenceTeacher
from core.humans.pixel import PixelTeacher
from core.humans.preference import ClosestCandidateTeacher, ScriptedPreferenceTeacher
from core.pretrain_cli import nearest_candidate_error
from core.sysid.finetune import FinetuneConfig, PreferenceSession
from core.sysid.models import READOUT, Pooling
from core.tasks import make_env
from core.types import check_task

WRONG_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
TASK_LABEL = {"wipe": ("desk height", "m"), "push": ("cube mass", "kg")}
TEACHERS: dict[str, Callable[[float], PreferenceTeacher]] = {
    "perfect": ClosestCandidateTeacher,
    "visible": ScriptedPreferenceTeacher,
}
"""Teacher families: level w is the wrong rate of the faked human or the mistake rate of
the visible-outcome teacher."""
PIXEL = "pixel"
"""The pixel teacher (mistake rate w): every answer films the query's clips as the server
does and judges their MP4 bytes alone (`core.experiments.pixel_films`)."""


@dataclass
class Worlds:
    """One task's held-out sessions (Fig 5's protocol): models, env, truths and worlds."""

    models: SysidModels
    env: TaskEnv
    worlds: list[SessionWorld]
    setup: dict[str, Any]


def prepare_worlds(task: str, quick: bool, seed: int, sessions: int) -> Worlds:
    """`sessions` worlds with truths drawn from Φ's range (seed + 7), each with its own
    slices and held-out rollouts (seed + 8), as every Fig 5 level sees them."""
    models = experiment_models(task, quick, seed)
    c = models.candidates
    env = make_env(task)
    truth_seed = seed + 7
    phis = draw_truths(c, sessions, np.random.default_rng(truth_seed))
    rng = np.random.default_rng(seed + 8)
    worlds = [make_world(env, models, phi, rng) for phi in phis]
    setup = {
        "truths": [round(p, 6) for p in phis],
        "truth_seed": truth_seed,
        "world_rng_seed": seed + 8,
        "session_seeds": [w.session_seed for w in worlds],
        "floor": float(np.mean([nearest_candidate_error(c, p) for p in phis])),
        "models": models.source,
    }
    return Worlds(models, env, worlds, setup)


def run_sessions(
    w: Worlds,
    teacher: PreferenceTeacher,
    steps: int,
    cfg: FinetuneConfig,
    pooling: Pooling = READOUT,
) -> dict[str, np.ndarray]:
    """{"heldout"|"own"|"mean"|"mode": (sessions, steps + 1) errors} of Alg 2 from the pretrained
    SI in every world (step 0 = pretrained), each session from its own seed; SI's belief
    read with `pooling` (the update does not depend on it)."""
    c = w.models.candidates
    sessions = len(w.worlds)
    errs = {k: np.zeros((sessions, steps + 1)) for k in ("heldout", "own", "mean", "mode")}
    for j, world in enumerate(w.worlds):
        session = PreferenceSession(
            copy.deepcopy(w.models.si), c, w.env, w.models.controller, world.phi, world.slices, cfg
        )
        srng = np.random.default_rng(world.session_seed)
        for k in range(steps + 1):
            if k:
                session.step(teacher, srng)
            sc = score(session.model, c, world, pooling)
            errs["heldout"][j, k], errs["own"][j, k] = sc.heldout, sc.own
            errs["mean"][j, k], errs["mode"][j, k] = sc.heldout_mean, sc.heldout_mode
    return errs


def session_errors(
    task: str,
    quick: bool,
    seed: int,
    steps: int,
    sessions: int,
    cfg: FinetuneConfig,
    family: str = "perfect",
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
    """{level: {"heldout"|"own"|"mean"|"mode": (sessions, steps + 1) errors}} and the setup."""
    w = prepare_worlds(task, quick, seed, sessions)
    if family == PIXEL:  # level w is the pixel teacher's mistake rate; each answer films
        with server_films(w.models.controller) as films:
            judges = {v: PixelTeacher(check_task(task), f"pixel:{v}") for v in WRONG_LEVELS}
            out = {
                str(wrong): run_sessions(w, FilmingPixelTeacher(films, judge), steps, cfg)
                for wrong, judge in judges.items()
            }
    else:
        out = {
            str(wrong): run_sessions(w, TEACHERS[family](wrong), steps, cfg)
            for wrong in WRONG_LEVELS
        }
    w.env.close()
    return out, w.setup


def run(out: Path, quick: bool, seed: int, teacher: str | None = None) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    family = teacher or "perfect"
    if family not in (*TEACHERS, PIXEL):
        raise ValueError(
            f"fig5 teacher must be one of {sorted((*TEACHERS, PIXEL))}, got {family!r}"
        )
    steps, sessions = (12, 6) if quick else (30, 40)
    cfg = FinetuneConfig(sampling="belief")
    summary: dict[str, Any] = {"steps": list(range(steps + 1))}
    rows: list[list[Any]] = []
    setups = {}
    for task in ("wipe", "push"):
        errs, setups[task] = session_errors(task, quick, seed, steps, sessions, cfg, family)
        summary[task] = {
            level: {
                "mean_error": e["heldout"].mean(axis=0).round(6).tolist(),
                "std_error": e["heldout"].std(axis=0).round(6).tolist(),
                "own_mean_error": e["own"].mean(axis=0).round(6).tolist(),
                "distribution_mean_error": e["mean"].mean(axis=0).round(6).tolist(),
                "mode_mean_error": e["mode"].mean(axis=0).round(6).tolist(),
                "worst_change": round(float((e["heldout"][:, -1] - e["heldout"][:, 0]).max()), 6),
                "sessions_worse": int((e["heldout"][:, -1] > e["heldout"][:, 0]).sum()),
                # The same by the mode: the estimate a finite Φ can express, never below
                # the floor, so a start closer than any candidate cannot count against it.
                "mode_worst_change": round(float((e["mode"][:, -1] - e["mode"][:, 0]).max()), 6),
                "mode_sessions_worse": int((e["mode"][:, -1] > e["mode"][:, 0]).sum()),
            }
            for level, e in errs.items()
        }
        summary[task]["floor"] = round(setups[task]["floor"], 6)
        for level, e in errs.items():
            for j in range(e["heldout"].shape[0]):
                rows += [
                    [task, level, j, k, float(e["heldout"][j, k]), float(e["own"][j, k])]
                    for k in range(steps + 1)
                ]
    summary["config"] = {
        "quick": quick,
        "seed": seed,
        "teacher": family,
        "sessions": sessions,
        "num_shown": cfg.num_shown,
        "p": cfg.p,
        "lr": cfg.lr,
        "bias_lr": cfg.bias_lr,
        "max_grad_norm": cfg.max_grad_norm,
        "loss": cfg.loss,
        "over_shown": cfg.over_shown,
        "sampling": cfg.sampling,
        "heldout": "2 fresh rollouts of each session's world; mean_error is held-out",
        "setups": setups,
    }
    write_csv(
        out / "fig5.csv", ["task", "wrong", "session", "step", "abs_error", "own_abs_error"], rows
    )
    _plot(out, summary)
    write_summary(out, summary)
    return summary


def _plot(out: Path, summary: dict[str, Any]) -> None:
    plt = pyplot()
    steps = np.array(summary["steps"])
    for task, (perfect_name, levels_name) in (("wipe", ("a", "b")), ("push", ("c", "d"))):
        label, units = TASK_LABEL[task]
        for name, levels in (
            (perfect_name, ["0.0"]),
            (levels_name, [str(w) for w in WRONG_LEVELS]),
        ):
            fig, ax = plt.subplots(figsize=(5, 3.5))
            ax.axhline(summary[task]["floor"], color="k", ls=":", lw=1, label="floor")
            for level in levels:
                m = np.array(summary[task][level]["mean_error"])
                s = np.array(summary[task][level]["std_error"])
                ax.plot(steps, m, label=f"wrong {float(level):.2f}")
                ax.fill_between(steps, m - s, m + s, alpha=0.15)
            ax.set_xlabel("preference steps")
            ax.set_ylabel(f"held-out |error| of {label} ({units})")
            ax.set_title(f"Fig 5({name}): {label}")
            ax.legend(fontsize=7)
            fig.tight_layout()
            fig.savefig(out / f"fig5{name}.png", dpi=120)
            plt.close(fig)
