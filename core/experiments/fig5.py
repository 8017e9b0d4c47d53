"""Fig 5: SI's estimation error over preference steps, desk height and cube mass.

For each task and wrong-preference level ε ∈ {0, 0.25, 0.5, 0.75, 1}, several
sessions with a true φ drawn from Φ: the session's slices come from one
rollout of the controller believing the prior (the middle of Φ); then Alg 2
runs `steps` preference steps with a `ScriptedPreferenceTeacher(ε)` and we
record |SI estimate - φ| after every step (step 0 = pretrained SI). Every
level sees the same sessions (true φ, slices, clip seeds) so the curves differ
only by the teacher.

Outputs: fig5.csv (task, wrong, session, step, error), fig5a..d.png as in the
paper ((a) desk height with perfect preferences, (b) desk height at all levels,
(c)/(d) the same for cube mass) and summary.json.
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

WRONG_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
TASK_LABEL = {"wipe": ("desk height", "m"), "push": ("cube mass", "kg")}


def session_errors(
    task: str, quick: bool, seed: int, steps: int, sessions: int, cfg: FinetuneConfig
) -> tuple[dict[str, np.ndarray], str]:
    """{level: (sessions, steps + 1) absolute errors} for one task."""
    models = experiment_models(task, quick, seed)
    c = models.candidates
    env = make_env(task)
    rng = np.random.default_rng(seed + 7)
    # Spread true φ over Φ: every candidate in turn, then repeat with new seeds.
    phis = [float(c.values[i % len(c)]) for i in rng.permutation(max(sessions, len(c)))[:sessions]]
    setups = []
    for phi in phis:
        s = rollout_slices(env, models.controller, phi, prior_phi(c), int(rng.integers(2**31)))
        setups.append((phi, s, int(rng.integers(2**31))))
    out: dict[str, np.ndarray] = {}
    for wrong in WRONG_LEVELS:
        teacher = ScriptedPreferenceTeacher(wrong)
        errs = np.zeros((sessions, steps + 1))
        for j, (phi, slices, sseed) in enumerate(setups):
            session = PreferenceSession(
                copy.deepcopy(models.si), c, env, models.controller, phi, slices, cfg
            )
            srng = np.random.default_rng(sseed)
            errs[j, 0] = abs(session.estimate() - phi)
            for k in range(steps):
                errs[j, k + 1] = abs(session.step(teacher, srng).estimate - phi)
        out[str(wrong)] = errs
    env.close()
    return out, models.source


def run(out: Path, quick: bool, seed: int) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    steps, sessions = (12, 4) if quick else (30, 20)
    cfg = FinetuneConfig(sampling="belief")
    summary: dict[str, Any] = {"steps": list(range(steps + 1))}
    rows: list[list[Any]] = []
    sources = {}
    for task in ("wipe", "push"):
        errs, sources[task] = session_errors(task, quick, seed, steps, sessions, cfg)
        summary[task] = {
            level: {
                "mean_error": e.mean(axis=0).round(6).tolist(),
                "std_error": e.std(axis=0).round(6).tolist(),
            }
            for level, e in errs.items()
        }
        for level, e in errs.items():
            for j in range(e.shape[0]):
                rows += [[task, level, j, k, float(e[j, k])] for k in range(e.shape[1])]
    summary["config"] = {
        "quick": quick,
        "seed": seed,
        "sessions": sessions,
        "num_shown": cfg.num_shown,
        "p": cfg.p,
        "lr": cfg.lr,
        "max_grad_norm": cfg.max_grad_norm,
        "loss": cfg.loss,
        "sampling": cfg.sampling,
        "models": sources,
    }
    write_csv(out / "fig5.csv", ["task", "wrong", "session", "step", "abs_error"], rows)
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
            for level in levels:
                m = np.array(summary[task][level]["mean_error"])
                s = np.array(summary[task][level]["std_error"])
                ax.plot(steps, m, label=f"wrong {float(level):.2f}")
                ax.fill_between(steps, m - s, m + s, alpha=0.15)
            ax.set_xlabel("preference steps")
            ax.set_ylabel(f"|error| of {label} ({units})")
            ax.set_title(f"Fig 5({name}): {label}")
            ax.legend(fontsize=7)
            fig.tight_layout()
            fig.savefig(out / f"fig5{name}.png", dpi=120)
            plt.close(fig)
