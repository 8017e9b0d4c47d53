"""Fig 4(b): desk-height estimation error of OSI, SI + preferences (Eq 2) and SI + CE.

At each ground-truth desk height, several sessions: the session's slices come
from one rollout of the controller believing the prior (0.81 m). OSI estimates
from those slices directly (it has no use for preferences); SI is fine-tuned for
`steps` preference steps with the soft loss (Eq 2) or the standard CE ablation,
each from the same pretrained weights, with the same teacher, candidate draws
and clip seeds, and the same learning rate. The teacher errs with probability
0.1 (a careful but imperfect person).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from core.experiments.sysid_common import experiment_models, pyplot, write_csv, write_summary
from core.humans.preference import ScriptedPreferenceTeacher
from core.pretrain_cli import prior_phi
from core.sysid.finetune import FinetuneConfig, PreferenceSession
from core.sysid.slices import rollout_slices
from core.tasks import make_env

MISTAKE_RATE = 0.1


def run(out: Path, quick: bool, seed: int) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    models = experiment_models("wipe", quick, seed)
    c = models.candidates
    truths = [0.77, 0.80, 0.83, 0.86] if quick else [0.76, 0.78, 0.80, 0.82, 0.84, 0.86]
    sessions, steps = (2, 12) if quick else (6, 30)
    teacher = ScriptedPreferenceTeacher(MISTAKE_RATE)
    env = make_env("wipe")
    rng = np.random.default_rng(seed + 11)
    errors: dict[str, list[list[float]]] = {"osi": [], "ours": [], "ours_ce": []}
    rows: list[list[Any]] = []
    for phi in truths:
        per: dict[str, list[float]] = {k: [] for k in errors}
        for j in range(sessions):
            slices = rollout_slices(
                env, models.controller, phi, prior_phi(c), int(rng.integers(2**31))
            )
            per["osi"].append(abs(models.osi.estimate(slices) - phi))
            sseed = int(rng.integers(2**31))
            for key, loss in (("ours", "soft"), ("ours_ce", "ce")):
                cfg = FinetuneConfig(loss=loss, sampling="belief")  # type: ignore[arg-type]
                session = PreferenceSession(
                    copy.deepcopy(models.si), c, env, models.controller, phi, slices, cfg
                )
                srng = np.random.default_rng(sseed)
                for _ in range(steps):
                    session.step(teacher, srng)
                per[key].append(abs(session.estimate() - phi))
            rows += [[phi, j, k, per[k][-1]] for k in errors]
        for k in errors:
            errors[k].append(per[k])
    env.close()
    summary: dict[str, Any] = {"ground_truths": truths}
    for k, e in errors.items():
        arr = np.array(e)
        summary[k] = {
            "abs_error": arr.mean(axis=1).round(6).tolist(),
            "std_error": arr.std(axis=1).round(6).tolist(),
            "mean_abs_error": round(float(arr.mean()), 6),
        }
    summary["config"] = {
        "quick": quick,
        "seed": seed,
        "sessions_per_truth": sessions,
        "preference_steps": steps,
        "teacher_mistake_rate": MISTAKE_RATE,
        "models": models.source,
    }
    write_csv(out / "fig4b.csv", ["ground_truth", "session", "method", "abs_error"], rows)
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
    ax.set_xticks(x, [f"{g:.2f}" for g in summary["ground_truths"]])
    ax.set_xlabel("ground-truth desk height (m)")
    ax.set_ylabel("|estimation error| (mm)")
    ax.set_title("Fig 4(b): desk height estimation")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "fig4b.png", dpi=120)
    plt.close(fig)
