"""`coachlab bench api`: wait from sending an answer to the next query being ready.

A real `coachlab serve` subprocess (free loopback port, fresh database, the default
models dir's checkpoints if present) is driven by simulated participants that behave
like people: each watches a query's clip through once (preference clips play side by
side, so the longest) and takes `decide_s` more before answering. The wait measured
runs from the answer POST to GET next returning the next query ready, so rendering
ahead during the think time counts as it does for a person.
"""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from server.simulate import Behaviour, SessionRun, simulate
from tests.support.harness import serve_subprocess

P95_GOAL_S = 1.0
"""The capacity criterion: p95 wait of all answers at a concurrency level."""


def _p(x: list[float], q: float) -> float | None:
    return round(float(np.percentile(x, q)), 4) if x else None


def _waits(runs: list[SessionRun]) -> tuple[list[float], list[float]]:
    return (
        [w for r in runs for w in r.feedback_waits],
        [w for r in runs for w in r.preference_waits],
    )


def _models_dir() -> Path | None:
    from core.policy.learned import checkpoint_path, models_dir

    d = models_dir(None)
    return d if checkpoint_path("wipe", "policy", d).is_file() else None


def run_bench(
    steps: int = 20,
    max_participants: int = 32,
    level_budget: int = 8,
    decide_s: float = 0.5,
    render_workers: int = 2,
    levels: tuple[int, ...] = (1, 2, 4, 8, 12, 16, 20, 24, 32),
) -> dict[str, Any]:
    behaviour = Behaviour(watch=True, decide_s=decide_s)
    models = _models_dir()
    t0 = time.perf_counter()
    with serve_subprocess(
        models_dir=models, serve_args=("--no-pretrain", "--render-workers", str(render_workers))
    ) as srv:
        fb = srv.create_study(
            {
                "name": "bench feedback",
                "task": "wipe",
                "mode": "feedback",
                "grid_rows": 3,
                "grid_cols": 3,
                "budget": steps,
                "seed": 0,
            }
        )
        pref = srv.create_study(
            {
                "name": "bench preference",
                "task": "wipe",
                "mode": "preference",
                "budget": steps,
                "n_way": 2,
                "seed": 0,
            }
        )
        fb_runs = simulate(srv.url, fb, "perfect", srv.token, behaviour=behaviour)
        pref_runs = simulate(srv.url, pref, "perfect", srv.token, behaviour=behaviour)
        fw, _ = _waits(fb_runs)
        _, pw = _waits(pref_runs)
        served, results = 0, []
        for n in (n for n in levels if n <= max_participants):
            # The demo's mix: feedback steps and 2-way preferences interleaved.
            study = srv.create_study(
                {
                    "name": f"bench {n} participants",
                    "task": "wipe",
                    "mode": "both",
                    "grid_rows": 3,
                    "grid_cols": 3,
                    "budget": level_budget,
                    "n_way": 2,
                    "seed": n,
                }
            )
            lt = time.perf_counter()
            runs = simulate(
                srv.url, study, "perfect", srv.token, n, n, seed=100 * n, behaviour=behaviour
            )
            lf, lp = _waits(runs)
            p95 = _p(lf + lp, 95)
            results.append(
                {
                    "participants": n,
                    "answers": sum(r.answers for r in runs),
                    "errors": sum(r.error is not None for r in runs),
                    "p50_wait_s": _p(lf + lp, 50),
                    "p95_wait_s": p95,
                    "feedback_p95_s": _p(lf, 95),
                    "preference_p95_s": _p(lp, 95),
                    # Not part of the criterion (no answer precedes it), reported as is.
                    "first_query_p95_s": _p([r.first_wait for r in runs if r.first_wait], 95),
                    "seconds": round(time.perf_counter() - lt, 1),
                }
            )
            print(f"bench api: {results[-1]}", flush=True)
            if p95 is None or p95 > P95_GOAL_S or any(r.error for r in runs):
                break
            served = n
        controller = fb_runs[0].controller if fb_runs else None
    return {
        "feedback_wait_p50_s": _p(fw, 50),
        "feedback_wait_p95_s": _p(fw, 95),
        "preference_wait_p50_s": _p(pw, 50),
        "preference_wait_p95_s": _p(pw, 95),
        "participants_served": served,
        "participants_goal_p95_s": P95_GOAL_S,
        "levels": results,
        "participant_behaviour": {
            "think_s": "longest clip duration of the query (watched once) + decide_s",
            "decide_s": decide_s,
            "wait_s": "answer POST sent -> GET /session/next returns the next query ready",
            "first_query_s": "join -> first query ready (not a wait after an answer)",
            "next": "GET /session/next?wait_s=5 (long-poll: returned when ready)",
            "arrival": "all participants of a level join at once",
        },
        "config": {
            "feedback": "wipe 3x3 grid, one participant, perfect teacher",
            "preference": "wipe 2-way, 40-tick (2 s) clips, belief sampling, one participant",
            "levels": f"mode 'both' (3x3 grid, 2-way), {level_budget} queries per session",
            "queries_per_session": steps,
            "render": "320x240",
            "render_workers": render_workers,
            "controller": controller,
            "models": "default models dir" if models is not None else "none (expert P)",
        },
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "mujoco_gl": os.environ.get("MUJOCO_GL"),
        },
        "seconds": round(time.perf_counter() - t0, 1),
        "all_feedback_waits_s": [round(w, 4) for w in fw],
        "all_preference_waits_s": [round(w, 4) for w in pw],
    }
