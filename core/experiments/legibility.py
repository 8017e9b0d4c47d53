"""Legibility as a number: can a teacher that sees only the pixels answer like the truth?

Clips are filmed by the server's own pipeline (`PreferenceSimulator.film` on the render
worker's renderer: 320x240, 10 fps, x264, the task's camera and inset) and judged by the
pixel teacher (`core.humans.pixel`) from their MP4 bytes alone.

1. Agreement. For true φ drawn from the continuous range Φ covers and one clip seed
   each, every candidate's clip is filmed once; for every pair of candidates the pixel
   teacher's choice (the better-looking clip) is compared with the paper's perfect
   teacher's (the candidate closer to the truth; equidistant pairs are left out), by the
   pair's gap in candidate steps ("1", "2", "3+"). A pixel "tie" counts as a disagreement.
2. System ID. Fig 5's protocol (continuous truths, held-out rollouts, the nearest-
   candidate floor; `core.experiments.fig5`) with the perfect teacher and with the pixel
   teacher, whose every answer films the query's clips and reads them.

The pixel teacher's colour thresholds and hover scale were set on clips of clip seed 3
(truths 0.77 and 0.805 m, 0.45 kg); this measurement draws its truths and clip seeds
from `seed` (other seeds, recorded in the summary).

`frames` says whose pixels the teacher reads, in both halves: "egl" (the default) the
server's EGL clips above; "browser" what participants now see, each clip filmed as a
state clip and drawn by the page's three.js renderer in headless Chromium at the same
size and frame rate, then encoded as the render workers encode
(`core.experiments.browser_films`; needs Playwright and Chromium). EGL stays the
default: it needs neither, and it is what the teacher's thresholds were set on.

Outputs: legibility.csv (agreement per pair), legibility_sysid.csv, legibility_agreement.png,
legibility_sysid.png and summary.json with `agreement.{task}.{gap}`,
`sysid.{task}.{teacher}.mean_error` and `frames`.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from core.clips import PreferenceSimulator
from core.experiments.browser_films import BrowserPage, browser_films
from core.experiments.fig5 import prepare_worlds, run_sessions
from core.experiments.pixel_films import FilmingPixelTeacher, server_films
from core.experiments.sysid_common import draw_truths, pyplot, write_csv, write_summary
from core.humans.pixel import PixelTeacher
from core.humans.preference import ClosestCandidateTeacher
from core.policy.controller import ExpertController, LowLevelController
from core.policy.learned import load_controller
from core.render.filmer import mp4_bytes
from core.sysid.finetune import FinetuneConfig
from core.tasks import candidates_for
from core.types import Task

TASKS: tuple[Task, ...] = ("wipe", "push")
GAPS = ("1", "2", "3+")
FRAMES = ("egl", "browser")
"""Whose pixels the pixel teacher reads: the server's EGL renderer or the page's."""
Films = Callable[[LowLevelController], AbstractContextManager[PreferenceSimulator]]
"""A controller -> a filming `PreferenceSimulator` whose clips are MP4s."""
CLIPS = {
    "egl": "PreferenceSimulator.film on worker_renderer 320x240, 10 fps",
    "browser": "state clips drawn by the viewer page (three.js, headless Chromium) "
    "at 320x240, frames at 10 fps, encoded with worker_renderer's settings",
}


def gap_key(gap: int) -> str:
    return "3+" if gap >= 3 else str(gap)


def agreement_rows(
    task: Task,
    controller: LowLevelController,
    truths: Sequence[float],
    seeds: Sequence[int],
    films_with: Films = server_films,
) -> list[dict[str, Any]]:
    """One row per (truth, candidate pair): the perfect and the pixel teacher's choice."""
    values = candidates_for(task).values
    judge = PixelTeacher(task)
    rows: list[dict[str, Any]] = []
    with films_with(controller) as films:
        for phi, seed in zip(truths, seeds, strict=True):
            clips = [mp4_bytes(films.film(task, phi, float(v), seed).clip) for v in values]
            scores = [o.score for o in judge.outcomes(clips)]
            for i, j in itertools.combinations(range(len(values)), 2):
                di, dj = abs(values[i] - phi), abs(values[j] - phi)
                if abs(di - dj) < 1e-12:
                    continue
                perfect = i if di < dj else j
                pixel = None if scores[i] == scores[j] else (i if scores[i] > scores[j] else j)
                rows.append(
                    {
                        "task": task,
                        "truth": round(phi, 6),
                        "clip_seed": seed,
                        "i": i,
                        "j": j,
                        "gap": gap_key(j - i),
                        "perfect": perfect,
                        "pixel": pixel,
                        "agree": pixel == perfect,
                    }
                )
    return rows


def agreement(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """{task: {gap: fraction of pairs where the pixel teacher chose as the perfect one}}."""
    out: dict[str, dict[str, float]] = {}
    for task in TASKS:
        out[task] = {}
        for gap in GAPS:
            hits = [r["agree"] for r in rows if r["task"] == task and r["gap"] == gap]
            if hits:
                out[task][gap] = round(float(np.mean(hits)), 4)
    return out


def sysid_curves(
    task: Task,
    quick: bool,
    seed: int,
    steps: int,
    sessions: int,
    films_with: Films = server_films,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """{"perfect"|"pixel": (sessions, steps + 1) held-out errors} on the same worlds."""
    w = prepare_worlds(task, quick, seed, sessions)
    cfg = FinetuneConfig(sampling="belief")
    out = {"perfect": run_sessions(w, ClosestCandidateTeacher(), steps, cfg)["heldout"]}
    with films_with(w.models.controller) as films:
        pixel = FilmingPixelTeacher(films, PixelTeacher(task))
        out["pixel"] = run_sessions(w, pixel, steps, cfg)["heldout"]
    w.env.close()
    return out, w.setup


def run(out: Path, quick: bool, seed: int, frames: str = "egl") -> dict[str, Any]:
    if frames not in FRAMES:
        raise ValueError(f"frames={frames!r} must be one of {FRAMES}")
    out.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        films_with: Films = server_films
        if frames == "browser":  # one Chromium and one page for the whole run
            page = stack.enter_context(BrowserPage())
            films_with = functools.partial(browser_films, page=page)
        return _measure(out, quick, seed, frames, films_with)


def _measure(out: Path, quick: bool, seed: int, frames: str, films_with: Films) -> dict[str, Any]:
    n_truths, steps, sessions = (1, 3, 1) if quick else (16, 20, 8)
    rng = np.random.default_rng(seed + 21)
    rows: list[dict[str, Any]] = []
    truths: dict[str, list[float]] = {}
    for task in TASKS:
        truths[task] = draw_truths(candidates_for(task), n_truths, rng)
        clip_seeds = [int(s) for s in rng.integers(2**31 - 1, size=n_truths)]
        # As fig5's models: the expert in quick runs, π_actual's checkpoint in full ones.
        controller = ExpertController() if quick else load_controller(task)
        rows += agreement_rows(task, controller, truths[task], clip_seeds, films_with)
    summary: dict[str, Any] = {"agreement": agreement(rows), "sysid": {}, "frames": frames}
    curve_rows: list[list[Any]] = []
    setups = {}
    for task in TASKS:
        curves, setups[task] = sysid_curves(task, quick, seed, steps, sessions, films_with)
        summary["sysid"][task] = {
            name: {
                "mean_error": e.mean(axis=0).round(6).tolist(),
                "std_error": e.std(axis=0).round(6).tolist(),
            }
            for name, e in curves.items()
        }
        summary["sysid"][task]["floor"] = round(setups[task]["floor"], 6)
        final = {name: float(e[:, -1].mean()) for name, e in curves.items()}
        summary["sysid"][task]["pixel_over_perfect"] = round(final["pixel"] / final["perfect"], 4)
        for name, e in curves.items():
            curve_rows += [
                [task, name, j, k, float(e[j, k])]
                for j in range(e.shape[0])
                for k in range(steps + 1)
            ]
    summary["pairs"] = {
        task: {gap: sum(r["task"] == task and r["gap"] == gap for r in rows) for gap in GAPS}
        for task in TASKS
    }
    summary["config"] = {
        "quick": quick,
        "seed": seed,
        "truth_seed": seed + 21,
        "agreement_truths": {t: [round(v, 6) for v in truths[t]] for t in TASKS},
        "tuned_on": "clip seed 3, truths 0.77 and 0.805 m (wipe), 0.45 kg (push)",
        "clips": CLIPS[frames],
        "sysid_steps": steps,
        "sysid_sessions": sessions,
        "sampling": "belief",
        "heldout": "2 fresh rollouts of each session's world; mean_error is held-out",
        "setups": setups,
    }
    header = ["task", "truth", "clip_seed", "i", "j", "gap", "perfect", "pixel", "agree"]
    write_csv(out / "legibility.csv", header, [[r[k] for k in header] for r in rows])
    write_csv(
        out / "legibility_sysid.csv",
        ["task", "teacher", "session", "step", "abs_error"],
        curve_rows,
    )
    _plot(out, summary, steps)
    write_summary(out, summary)
    return summary


def _plot(out: Path, summary: dict[str, Any], steps: int) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    width = 0.35
    for k, task in enumerate(TASKS):
        vals = [summary["agreement"][task].get(g, np.nan) for g in GAPS]
        ax.bar(np.arange(len(GAPS)) + (k - 0.5) * width, vals, width, label=task)
    ax.set_xticks(range(len(GAPS)), [f"gap {g}" for g in GAPS])
    ax.set_ylim(0, 1)
    ax.set_ylabel("pixel teacher agrees with perfect")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "legibility_agreement.png", dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    x = np.arange(steps + 1)
    for ax, task in zip(axes, TASKS, strict=True):
        s = summary["sysid"][task]
        ax.axhline(s["floor"], color="k", ls=":", lw=1, label="floor")
        for name in ("perfect", "pixel"):
            ax.plot(x, s[name]["mean_error"], label=name)
        ax.set_xlabel("preference answers")
        ax.set_ylabel("held-out |error|")
        ax.set_title(task)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "legibility_sysid.png", dpi=120)
    plt.close(fig)
