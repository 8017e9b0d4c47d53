"""The visible-outcome teacher's bias: which φ do the clips make look best?

For true φ drawn from the continuous range of Φ and several clip seeds, the clip
controller runs believing every candidate of Φ (the one clip pipeline); the
visible-outcome score (`ClipOutcome.score`, what `ScriptedPreferenceTeacher` judges) is
averaged over the seeds. The teacher's preferred φ for that world is the vertex of a
parabola through the best candidate's expected score and its neighbours', and its bias
is preferred - true φ. Unbiased means that the clip run with the true φ scores best in
expectation, so a perfect visible-outcome teacher points at the truth.

Tuning and evaluation use different seeds: the calibrations (the wipe force bar's
nominal mark from clips of seeds 500..503; the push's good stop point,
`core.humans.outcomes.PUSH_GOOD_STOP`, from this measurement with `--seed 1`) and the
default measurement (seed 0; seed-derived truths and clip seeds, recorded in the
summary). A clip's outcome varies with the layout more than a spacing of belief moves
it (push: ±5-15 mm against ~8 mm per 0.1 kg), so the full mode averages 16 clip seeds
per candidate; the summary gives the standard error of the mean bias beside it.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from core.clips.preference import run_preference_clip
from core.experiments.sysid_common import (
    SysidModels,
    draw_truths,
    experiment_models,
    write_summary,
)
from core.tasks import make_env

FULL_TRUTHS, FULL_CLIP_SEEDS = 8, 16
"""Worlds per task and clip seeds per candidate of the full measurement."""
QUICK_TRUTHS, QUICK_CLIP_SEEDS = 3, 2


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


@lru_cache(maxsize=2)
def _models(task: str, quick: bool, seed: int) -> SysidModels:
    return experiment_models(task, quick, seed)


def expected_scores(
    task: str, quick: bool, seed: int, phi: float, clip_seeds: list[int]
) -> np.ndarray:
    """(|Φ|,): each candidate's visible-outcome score in world φ, averaged over the seeds."""
    models = _models(task, quick, seed)
    env = make_env(task)
    try:
        return np.array(
            [
                np.mean(
                    [
                        run_preference_clip(env, models.controller, phi, float(v), s).outcome.score
                        for s in clip_seeds
                    ]
                )
                for v in models.candidates.values
            ]
        )
    finally:
        env.close()


def measure_bias(
    task: str, quick: bool, seed: int, truths: int, seeds: int, workers: int = 1
) -> dict[str, Any]:
    c = _models(task, quick, seed).candidates
    rng = np.random.default_rng(seed + 31)
    phis = draw_truths(c, truths, rng)
    clip_seeds = [int(s) for s in rng.integers(2**31, size=seeds)]
    args = [(task, quick, seed, phi, clip_seeds) for phi in phis]
    if workers <= 1:
        scores = [expected_scores(*a) for a in tqdm(args, desc=f"bias {task}", unit="world")]
    else:
        ctx = multiprocessing.get_context("spawn")  # no forked MuJoCo/torch state
        with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
            futures = [pool.submit(expected_scores, *a) for a in args]
            scores = [f.result() for f in tqdm(futures, desc=f"bias {task}", unit="world")]
    rows = []
    for phi, s in zip(phis, scores, strict=True):
        pref = preferred_phi(c.values, s)
        rows.append({"truth": round(phi, 6), "preferred": round(pref, 6), "bias": pref - phi})
    bias = np.array([r["bias"] for r in rows])
    spacing = float(np.diff(c.values).mean())
    std_error = float(bias.std(ddof=1) / np.sqrt(len(bias))) if len(bias) > 1 else float("nan")
    return {
        "mean_bias": round(float(bias.mean()), 6),
        "mean_bias_std_error": round(std_error, 6),
        "mean_abs_bias": round(float(np.abs(bias).mean()), 6),
        "spacing": spacing,
        "mean_bias_over_spacing": round(float(bias.mean()) / spacing, 4),
        "worlds": rows,
        "clip_seeds": clip_seeds,
        "truth_seed": seed + 31,
        "models": _models(task, quick, seed).source,
    }


def run(out: Path, quick: bool, seed: int) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    truths, seeds = (QUICK_TRUTHS, QUICK_CLIP_SEEDS) if quick else (FULL_TRUTHS, FULL_CLIP_SEEDS)
    # Quick mode trains its tiny models in-process; the full mode loads checkpoints per worker.
    workers = 1 if quick else 2
    summary: dict[str, Any] = {
        task: measure_bias(task, quick, seed, truths, seeds, workers) for task in ("wipe", "push")
    }
    summary["config"] = {"quick": quick, "seed": seed, "truths": truths, "clip_seeds": seeds}
    write_summary(out, summary)
    return summary
