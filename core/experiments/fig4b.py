"""Fig 4(b): desk-height estimation error of OSI, SI + preferences (Eq 2) and SI + CE.

Ground truths are drawn from the continuous range Φ covers (between candidates, not on
them). At each truth, several sessions: the session's own slices come from one rollout
of the controller believing the prior (0.81 m), and two more rollouts of the same world
with fresh seeds are held out. OSI estimates from the own slices (it has no use for
preferences); SI is fine-tuned for `steps` preference steps with the soft loss (Eq 2)
or the standard CE ablation, each from the same pretrained weights, with the same
teacher, candidate draws and learning rate. Every method is then scored on the held-out
rollouts (the headline) and on the own slices; OSI gets the same data, trained on the
same continuous φ, and is read by the median of its slices' predictions (`OSI_READOUT`,
its better pool on the tuning seed; the mean pool's figure is kept beside it), SI by
the log-linear pool (`READOUT`), its estimate the pretrained SI's physics estimate
placed inside the candidates' cells the fine-tuned belief weighs (`anchored_estimate`;
the distribution's mean and mode beside it). `floor` is the nearest candidate's error,
the best a single candidate can do. The default teacher is the paper's faked human ("perfect": the
candidate closest to the truth).
"""

from __future__ import annotations

import copy
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from core.experiments.pixel_films import preference_teacher_for
from core.experiments.sysid_common import (
    draw_truths,
    experiment_models,
    make_world,
    pyplot,
    score,
    write_csv,
    write_summary,
)
from core.pretrain_cli import nearest_candidate_error
from core.sysid.finetune import FinetuneConfig, PreferenceSession
from core.sysid.models import OSI_READOUT, READOUT
from core.tasks import make_env

DEFAULT_TEACHER = "perfect"
METHODS = ("osi", "ours", "ours_ce")
SESSION_CONFIG = FinetuneConfig(sampling="belief")
"""Alg 2's settings for both losses (`ours` soft, `ours_ce` CE): the defaults, belief queries."""


def run(out: Path, quick: bool, seed: int, teacher: str | None = None) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    spec = teacher or DEFAULT_TEACHER
    models = experiment_models("wipe", quick, seed)
    c = models.candidates
    n_truths, sessions, steps = (4, 2, 12) if quick else (6, 6, 30)
    truth_rng = np.random.default_rng(seed + 11)
    truths = sorted(draw_truths(c, n_truths, truth_rng))
    films = ExitStack()  # a pixel teacher's renderer, closed with the env
    judge = preference_teacher_for(spec, "wipe", models.controller, films)
    env = make_env("wipe")
    rng = np.random.default_rng(seed + 12)
    fields = ("heldout", "own", "heldout_mean", "heldout_mode")
    errors: dict[str, dict[str, list[list[float]]]] = {k: {f: [] for f in fields} for k in METHODS}
    rows: list[list[Any]] = []
    session_seeds: list[int] = []
    osi_mean_pool: list[float] = []  # OSI read by the mean of its slices, for reference
    for phi in truths:
        per: dict[str, dict[str, list[float]]] = {k: {f: [] for f in fields} for k in METHODS}
        for j in range(sessions):
            world = make_world(env, models, phi, rng)
            session_seeds.append(world.session_seed)
            osi_own = abs(models.osi.estimate(world.slices) - phi)
            osi_held = abs(models.osi.estimate(world.heldout) - phi)
            for f, v in zip(fields, (osi_held, osi_own, osi_held, osi_held), strict=True):
                per["osi"][f].append(v)
            osi_mean_pool.append(abs(models.osi.estimate(world.heldout, "mean") - phi))
            for key, loss in (("ours", "soft"), ("ours_ce", "ce")):
                cfg = replace(SESSION_CONFIG, loss=loss)  # type: ignore[arg-type]
                session = PreferenceSession(
                    copy.deepcopy(models.si), c, env, models.controller, phi, world.slices, cfg
                )
                srng = np.random.default_rng(world.session_seed)
                for _ in range(steps):
                    session.step(judge, srng)
                sc = score(session.model, c, world)
                for f in fields:
                    per[key][f].append(getattr(sc, f))
            rows += [
                [phi, j, k, per[k]["heldout"][-1], per[k]["own"][-1], per[k]["heldout_mode"][-1]]
                for k in METHODS
            ]
        for k in METHODS:
            for f in fields:
                errors[k][f].append(per[k][f])
    env.close()
    films.close()
    floor = [nearest_candidate_error(c, phi) for phi in truths]
    summary: dict[str, Any] = {"ground_truths": [round(t, 6) for t in truths]}
    for k in METHODS:
        held = np.array(errors[k]["heldout"])
        summary[k] = {
            "abs_error": held.mean(axis=1).round(6).tolist(),
            "std_error": held.std(axis=1).round(6).tolist(),
            "mean_abs_error": round(float(held.mean()), 6),
            "own_abs_error": np.array(errors[k]["own"]).mean(axis=1).round(6).tolist(),
            "own_mean_abs_error": round(float(np.mean(errors[k]["own"])), 6),
        }
        if k == "osi":
            summary[k]["pooling"] = OSI_READOUT
            summary[k]["mean_pool_mean_abs_error"] = round(float(np.mean(osi_mean_pool)), 6)
        else:
            summary[k]["pooling"] = READOUT
            summary[k]["estimate"] = "anchored"
            dist = np.array(errors[k]["heldout_mean"])
            summary[k]["distribution_mean_abs_error"] = round(float(dist.mean()), 6)
            mode = np.array(errors[k]["heldout_mode"])
            summary[k]["mode_abs_error"] = mode.mean(axis=1).round(6).tolist()
            summary[k]["mode_mean_abs_error"] = round(float(mode.mean()), 6)
    summary["floor"] = {
        "abs_error": [round(f, 6) for f in floor],
        "mean_abs_error": round(float(np.mean(floor)), 6),
    }
    summary["config"] = {
        "quick": quick,
        "seed": seed,
        "truth_seed": seed + 11,
        "session_rng_seed": seed + 12,
        "session_seeds": session_seeds,
        "sessions_per_truth": sessions,
        "preference_steps": steps,
        "teacher": spec,
        "heldout": "2 fresh rollouts of each session's world; abs_error is held-out",
        "models": models.source,
        "lr": SESSION_CONFIG.lr,
        "bias_lr": SESSION_CONFIG.bias_lr,
        "max_grad_norm": SESSION_CONFIG.max_grad_norm,
        "sampling": SESSION_CONFIG.sampling,
    }
    write_csv(
        out / "fig4b.csv",
        ["ground_truth", "session", "method", "abs_error", "own_abs_error", "mode_abs_error"],
        rows,
    )
    _plot(out, summary)
    write_summary(out, summary)
    return summary


def _plot(out: Path, summary: dict[str, Any]) -> None:
    plt = pyplot()
    x = np.arange(len(summary["ground_truths"]))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for i, (key, label) in enumerate(
        (("osi", "OSI"), ("ours", "SI + preferences (Eq 2)"), ("ours_ce", "SI + preferences (CE)"))
    ):
        ax.bar(
            x + (i - 1) * 0.27,
            np.array(summary[key]["abs_error"]) * 1000,
            0.27,
            yerr=np.array(summary[key]["std_error"]) * 1000,
            label=label,
        )
    ax.scatter(
        x,
        np.array(summary["floor"]["abs_error"]) * 1000,
        color="k",
        marker="_",
        s=200,
        label="nearest candidate (floor)",
        zorder=3,
    )
    ax.set_xticks(x, [f"{g:.3f}" for g in summary["ground_truths"]])
    ax.set_xlabel("ground-truth desk height (m)")
    ax.set_ylabel("|error| on held-out rollouts (mm)")
    ax.set_title("Fig 4(b): desk height estimation")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4b.png", dpi=120)
    plt.close(fig)
