"""Answer-to-next-query wait (p50/p95) for feedback steps and 2-way preferences, and capacity.

A real `coachlab serve` subprocess (free loopback port, fresh database, the default
models dir's checkpoints if present) is driven by simulated participants through the
public API. How they pace themselves is the profile: `--watch full` (today's) watches
each query's clip through once (preference clips play side by side, so the longest)
and takes `--think-s` more; `--watch none` (fast participants) answers `--think-s`
after the query arrives. The wait runs from the answer POST to GET next returning the
next query ready, so whatever is prepared during the think time counts as it does for
a person.

Two parts:
- the mix: `--participants` N join at once (all N within a second), half of them in a
  feedback study, half in a preference study, `--steps` queries each; waits p50/p95
  per kind, the first query's time after joining, the preference study's clip cache
  hit rate;
- capacity: levels of N participants in a mode-'both' study until the p95 of all
  waits passes 1 s (`participants_served` is the last level under it).

`--clips browser` (default) runs studies whose clips the page draws (the server only
simulates; each participant downloads its state clips and, once, the scene, as the page
does); `--clips video` runs the same with MP4s rendered by the server. Besides the waits
it reports the server's CPU per answer, the clips' size on the wire and how often the
next query was ready before the answer that led to it arrived.

Every study uses the speed features (docs/server.md, "Never waiting"): a pool of N
ready sessions, 8 shared start states with true φ on the candidates (so clips are
shared through the cache), preference queries planned one answer ahead; `--plain`
runs the same participants against studies without them.
"""

from __future__ import annotations

import argparse
import os
import platform
import sqlite3
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from server.simulate import Behaviour, SessionRun, simulate
from tests.support.harness import Served, serve_subprocess

P95_GOAL_S = 1.0
"""The capacity criterion: p95 wait of all answers at a concurrency level."""
LEVELS = (1, 2, 4, 8, 12, 16, 20, 24, 32, 40, 48, 64, 80, 100, 128, 160)
START_STATES = 8
"""Shared start states of the bench's studies (`speed.start_states`)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--participants", type=int, default=20, help="the mix: half feedback, half preference"
    )
    parser.add_argument("--steps", type=int, default=10, help="queries per session in the mix")
    parser.add_argument(
        "--max-participants", type=int, default=160, help="the largest capacity level"
    )
    parser.add_argument(
        "--clips",
        choices=("browser", "video"),
        default="browser",
        help="clips the page draws from streamed poses, or MP4s the server renders",
    )
    parser.add_argument(
        "--level-budget", type=int, default=8, help="queries per session at each level"
    )
    parser.add_argument(
        "--think-s",
        type=float,
        default=0.5,
        help="seconds a participant takes before answering: after watching the clip "
        "through (--watch full) or after the query arrives (--watch none)",
    )
    parser.add_argument("--watch", choices=("full", "none"), default="full")
    parser.add_argument(
        "--render-workers", type=int, default=2, help="`coachlab serve --render-workers N`"
    )
    parser.add_argument(
        "--plain",
        action="store_true",
        help="studies without a pool, shared start states or preferences planned ahead",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    return run_bench(
        participants=args.participants,
        steps=args.steps,
        max_participants=args.max_participants,
        level_budget=args.level_budget,
        behaviour=Behaviour(watch=args.watch == "full", decide_s=args.think_s, fetch_clips=True),
        render_workers=args.render_workers,
        speed=not args.plain,
        clips=args.clips,
    )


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


def study_body(
    name: str, mode: str, budget: int, pool: int, seed: int, speed: bool, clips: str = "browser"
) -> dict[str, Any]:
    """A wipe study of the bench: 3x3 grid, 2-way preferences; with `speed`, a pool of
    `pool` sessions, shared start states, true φ on the candidates, planned ahead."""
    body: dict[str, Any] = {
        "name": name,
        "task": "wipe",
        "mode": mode,
        "grid_rows": 3,
        "grid_cols": 3,
        "budget": budget,
        "n_way": 2,
        "seed": seed,
        "clips": clips,
    }
    if speed:
        body["true_phi"] = {"kind": "candidates"}
        body["speed"] = {
            "pool_size": pool,
            "start_states": START_STATES,
            "preference_ahead": True,
        }
    return body


def _pool(srv: Served, study: str) -> dict[str, Any]:
    with srv.client() as c:
        r = c.get(f"/api/v1/studies/{study}/pool")
        r.raise_for_status()
        out: dict[str, Any] = r.json()
        return out


def wait_for_pools(srv: Served, studies: list[str], timeout_s: float = 600.0) -> float:
    """Block until every study's pool is full and ready; the seconds it took."""
    t0 = time.perf_counter()
    while True:
        states = [_pool(srv, s) for s in studies]
        if all(p["ready"] >= p["size"] for p in states):
            return round(time.perf_counter() - t0, 1)
        if time.perf_counter() - t0 > timeout_s:
            raise RuntimeError(f"pools not ready after {timeout_s} s: {states}")
        time.sleep(0.5)


def join_spread_s(srv: Served, studies: list[str]) -> float | None:
    """Seconds between the first and the last join of `studies` (sessions' created_at)."""
    times = []
    with srv.client() as c:
        for s in studies:
            for row in c.get(f"/api/v1/studies/{s}/sessions").json()["data"]:
                times.append(datetime.fromisoformat(row["created_at"]).timestamp())
    return round(max(times) - min(times), 3) if times else None


def _simulate_together(
    srv: Served, groups: list[tuple[str, int]], seed: int, behaviour: Behaviour
) -> list[list[SessionRun]]:
    """`groups` of (study, participants) all at once (one thread per participant)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=len(groups)) as pool:
        futures = [
            pool.submit(
                simulate, srv.url, study, "perfect", srv.token, n, n, seed + 1000 * i, behaviour
            )
            for i, (study, n) in enumerate(groups)
        ]
        return [f.result() for f in futures]


def _mix(
    srv: Served, participants: int, steps: int, behaviour: Behaviour, speed: bool, clips: str
) -> dict[str, Any]:
    half = max(1, participants // 2)
    fb = srv.create_study(
        study_body("bench mix feedback", "feedback", steps, half, 1, speed, clips)
    )
    pref = srv.create_study(
        study_body(
            "bench mix preference", "preference", steps, participants - half, 2, speed, clips
        )
    )
    prepared_s = wait_for_pools(srv, [fb, pref])
    t0 = time.perf_counter()
    fb_runs, pref_runs = _simulate_together(
        srv, [(fb, half), (pref, participants - half)], 7, behaviour
    )
    fw, _ = _waits(fb_runs)
    _, pw = _waits(pref_runs)
    runs = fb_runs + pref_runs
    cache = _pool(srv, pref)
    return {
        "feedback_wait_p50_s": _p(fw, 50),
        "feedback_wait_p95_s": _p(fw, 95),
        "preference_wait_p50_s": _p(pw, 50),
        "preference_wait_p95_s": _p(pw, 95),
        "first_query_p50_s": _p([r.first_wait for r in runs if r.first_wait is not None], 50),
        "first_query_p95_s": _p([r.first_wait for r in runs if r.first_wait is not None], 95),
        "join_spread_s": join_spread_s(srv, [fb, pref]),
        "clip_cache_hit_rate": cache["clip_cache_hit_rate"],
        "clip_cache": {k: cache[k] for k in ("clips", "cached_clips")},
        "answers": sum(r.answers for r in runs),
        "errors": [r.error for r in runs if r.error],
        "clip_bytes": [b for r in runs for b in r.clip_bytes],
        "ready_before_answer_rate": ready_before_answer_rate(srv, [r.session_id for r in runs]),
        "pool_prepared_s": prepared_s,
        "seconds": round(time.perf_counter() - t0, 1),
        "controller": fb_runs[0].controller if fb_runs else None,
        "all_feedback_waits_s": [round(w, 4) for w in fw],
        "all_preference_waits_s": [round(w, 4) for w in pw],
    }


def _levels(
    srv: Served,
    max_participants: int,
    budget: int,
    behaviour: Behaviour,
    speed: bool,
    clips: str,
) -> tuple[int, list[dict[str, Any]]]:
    served, results = 0, []
    for n in (n for n in LEVELS if n <= max_participants):
        # The demo's mix: feedback steps and 2-way preferences interleaved.
        body = study_body(f"bench {n} participants", "both", budget, n, n, speed, clips)
        study = srv.create_study(body)
        prepared_s = wait_for_pools(srv, [study])
        lt = time.perf_counter()
        (runs,) = _simulate_together(srv, [(study, n)], 100 * n, behaviour)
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
                "clip_cache_hit_rate": _pool(srv, study)["clip_cache_hit_rate"],
                "ready_before_answer_rate": ready_before_answer_rate(
                    srv, [r.session_id for r in runs]
                ),
                "pool_prepared_s": prepared_s,
                "seconds": round(time.perf_counter() - lt, 1),
            }
        )
        print(f"bench api: {results[-1]}", flush=True)
        if p95 is None or p95 > P95_GOAL_S or any(r.error for r in runs):
            break
        served = n
    return served, results


def ready_before_answer_rate(srv: Served, sessions: list[str]) -> float | None:
    """Of the answers in `sessions` that had a next query, the share whose next query's
    clips were all stored before the answer arrived (the server's own clock: clip rows'
    created_at against the answer's received_at), read from the server's SQLite store."""
    db = srv.root / "data" / "coachlab.db"
    if not sessions or not db.is_file():
        return None
    marks = ",".join("?" * len(sessions))
    sql = f"""
        SELECT a.received_at, (
            SELECT MAX(c.created_at) FROM clips c WHERE c.query_id = (
                SELECT q2.id FROM queries q2
                WHERE q2.session_id = a.session_id AND q2.seq > q.seq
                  AND q2.status IN ('ready', 'answered')
                ORDER BY q2.seq LIMIT 1))
        FROM answers a JOIN queries q ON q.id = a.query_id
        WHERE a.session_id IN ({marks})"""
    with sqlite3.connect(db) as conn:
        rows = [(got, ready) for got, ready in conn.execute(sql, sessions) if ready is not None]
    if not rows:
        return None
    return round(sum(ready <= got for got, ready in rows) / len(rows), 4)


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def run_bench(
    participants: int = 20,
    steps: int = 10,
    max_participants: int = 40,
    level_budget: int = 8,
    behaviour: Behaviour | None = None,
    render_workers: int = 2,
    speed: bool = True,
    clips: str = "browser",
) -> dict[str, Any]:
    behaviour = behaviour or Behaviour(watch=True, decide_s=0.5, fetch_clips=True)
    models = _models_dir()
    t0 = time.perf_counter()
    load_before = _load()
    cpu0 = os.times()
    with serve_subprocess(
        models_dir=models, serve_args=("--no-pretrain", "--render-workers", str(render_workers))
    ) as srv:
        mix = _mix(srv, participants, steps, behaviour, speed, clips)
        shown = {k: v for k, v in mix.items() if not k.startswith("all_") and k != "clip_bytes"}
        print(f"bench api mix: {shown}", flush=True)
        served, levels = _levels(srv, max_participants, level_budget, behaviour, speed, clips)
    # The server and its render workers have exited and been waited for: their CPU time.
    cpu1 = os.times()
    server_cpu_s = (cpu1.children_user + cpu1.children_system) - (
        cpu0.children_user + cpu0.children_system
    )
    answers = mix["answers"] + sum(lv["answers"] for lv in levels)
    return {
        **{k: mix[k] for k in mix if k.endswith("_s") or k.startswith("clip_cache")},
        "participants_served": served,
        "participants_goal_p95_s": P95_GOAL_S,
        "mix": {k: mix[k] for k in ("answers", "errors", "seconds", "controller", "clip_cache")},
        "server_cpu_s": round(server_cpu_s, 1),
        "server_cpu_s_per_answer": round(server_cpu_s / answers, 3) if answers else None,
        "server_cpu_per_answer_ms": round(1000 * server_cpu_s / answers, 1) if answers else None,
        "clip_bytes_p50": int(np.median(mix["clip_bytes"])) if mix["clip_bytes"] else None,
        "ready_before_answer_rate": mix["ready_before_answer_rate"],
        "clips": clips,
        "levels": levels,
        "participant_behaviour": {
            "watch": "full" if behaviour.watch else "none",
            "think_s": behaviour.decide_s,
            "answers": "think_s after watching the longest clip through"
            if behaviour.watch
            else "think_s after the query arrives",
            "wait_s": "answer POST sent -> GET /session/next returns the next query ready",
            "first_query_s": "join -> first query ready (not a wait after an answer)",
            "next": "GET /session/next?wait_s=5 (long-poll: returned when ready)",
            "arrival": "all participants of the mix (of a level) join at once",
        },
        "config": {
            "mix": f"{participants} participants: wipe 3x3 feedback and 2-way preference "
            f"studies, {steps} queries per session",
            "levels": f"mode 'both' (3x3 grid, 2-way), {level_budget} queries per session",
            "speed": {
                "pool_size": "participants of the study",
                "start_states": START_STATES,
                "true_phi": "candidates",
                "preference_ahead": True,
            }
            if speed
            else "none (--plain)",
            "render": "state clips (the page draws them)" if clips == "browser" else "320x240 MP4",
            "render_workers": render_workers,
            "models": "default models dir" if models is not None else "none (expert P)",
        },
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "mujoco_gl": os.environ.get("MUJOCO_GL"),
            "load_before": load_before,
            "load_after": _load(),
        },
        "seconds": round(time.perf_counter() - t0, 1),
    }
