"""`coachlab bench api`: wait from an acknowledged answer to the next ready query."""

from __future__ import annotations

from typing import Any

import numpy as np

from server.harness import serve_subprocess
from server.simulate import simulate


def _p(x: list[float], q: float) -> float | None:
    return float(np.percentile(x, q)) if x else None


def run_bench(steps: int = 20, max_participants: int = 32) -> dict[str, Any]:
    with serve_subprocess() as srv:
        fb = srv.create_study(
            {
                "name": "bench fb",
                "task": "wipe",
                "mode": "feedback",
                "grid_rows": 3,
                "grid_cols": 3,
                "budget": steps,
            }
        )
        pref = srv.create_study(
            {
                "name": "bench pref",
                "task": "wipe",
                "mode": "preference",
                "budget": steps,
                "n_way": 2,
            }
        )
        fb_runs = simulate(srv.url, fb, "perfect", srv.token)
        pref_runs = simulate(srv.url, pref, "perfect", srv.token)
        fw = [w for r in fb_runs for w in r.feedback_waits]
        pw = [w for r in pref_runs for w in r.preference_waits]
        served, levels = 0, []
        n = 1
        while n <= max_participants:
            study = srv.create_study(
                {
                    "name": f"bench {n}",
                    "task": "wipe",
                    "mode": "preference",
                    "budget": 4,
                    "n_way": 2,
                }
            )
            runs = simulate(srv.url, study, "perfect", srv.token, sessions=n, concurrency=n)
            waits = [w for r in runs for w in r.preference_waits + r.feedback_waits]
            p95 = _p(waits, 95)
            levels.append({"participants": n, "p95_wait_s": p95})
            if p95 is None or p95 > 1.0:
                break
            served = n
            n *= 2
    return {
        "feedback_wait_p50_s": _p(fw, 50),
        "feedback_wait_p95_s": _p(fw, 95),
        "preference_wait_p50_s": _p(pw, 50),
        "preference_wait_p95_s": _p(pw, 95),
        "participants_served": served,
        "levels": levels,
        "all_feedback_waits_s": fw,
        "all_preference_waits_s": pw,
    }
