"""The visible-outcome teacher's bias: which φ do the clips make look best?

For true φ drawn from the continuous range of Φ and several clip seeds, the clip
controller runs believing every candidate of Φ (the one clip pipeline); the
visible-outcome score (`ClipOutcome.score`, what `ScriptedPreferenceTeacher` judges) is
averaged over the seeds. The teacher's preferred φ for that world is the vertex of a
parabola through the best candidate's expected score and its neighbours', and its bias
is preferred - true φ. Unbiased means that the clip run with the true φ scores best in
expectation, so a perfect visible-outcome teacher points at the truth.

Tuning and evaluation use different seeds: `calibration` (the wipe force bar's nominal
mark was set from clips of seeds 500..503) and this measurement (seed-derived, recorded
in the summary).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from core.clips.preference import run_preference_clip
from core.experiments.sysid_common import draw_truths, experiment_models, write_summary
from core.tasks import make_env


def preferred_phi(values: np.ndarray, scores: np.ndarray) -> float:
    """The vertex of the parabola through the best score and its neighbours (at the edge
    of Φ: the three end candidates), clamped to one spacing around the middle one."""
    best = int(np.argmax(scores))
    i = min(max(best, 1), len(values) - 2)
    y0, y1, y2 = scores[i - 1], scores[i], scores[i + 1]
    denom = y0 - 2 * y1 + y2
    if denom >= 0:  # not concave around the best: no vertex to interpolate
        return float(values[best])
    step = float(values[i + 1] - values[i])
    return float(values[i] + np.clip(0.5 * (y0 - y2) / denom, -1.0, 1.0) * step)


def measure_bias(task: str, quick: bool, seed: int, truths: int, seeds: int) -> dict[str, Any]:
    models = experiment_models(task, quick, seed)
    c = models.candidates
    env = make_env(task)
    rng = np.random.default_rng(seed + 31)
    phis = draw_truths(c, truths, rng)
    clip_seeds = [int(s) for s in rng.integers(2**31, size=seeds)]
    rows = []
    for phi in phis:
        scores = np.array(
            [
                [
                    run_preference_clip(env, models.controller, phi, float(v), s).outcome.score
                    for s in clip_seeds
                ]
                for v in c.values
            ]
        ).mean(axis=1)
        pref = preferred_phi(c.values, scores)
        rows.append({"truth": round(phi, 6), "preferred": round(pref, 6), "bias": pref - phi})
    env.close()
    bias = np.array([r["bias"] for r in rows])
    spacing = float(np.diff(c.values).mean())
    return {
        "mean_bias": round(float(bias.mean()), 6),
        "mean_abs_bias": round(float(np.abs(bias).mean()), 6),
        "spacing": spacing,
        "mean_bias_over_spacing": round(float(bias.mean()) / spacing, 4),
        "worlds": rows,
        "clip_seeds": clip_seeds,
        "truth_seed": seed + 31,
        "models": models.source,
    }


def run(out: Path, quick: bool, seed: int) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    truths, seeds = (3, 2) if quick else (8, 4)
    summary: dict[str, Any] = {
        task: measure_bias(task, quick, seed, truths, seeds) for task in ("wipe", "push")
    }
    summary["config"] = {"quick": quick, "seed": seed, "truths": truths, "clip_seeds": seeds}
    write_summary(out, summary)
    return summary
