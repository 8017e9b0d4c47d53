"""Join flood: participants' p95 wait with and without a flood of joins from one address.

A real `coachlab serve` (fresh database, 2 render workers, the default join limits)
serves `--participants` simulated people who watch each clip and take `decide_s` more,
as `coachlab bench api` does. Phases, each on a fresh study of the same config: the
unloaded baseline; the same with `--flood-joins` joins in `--flood-seconds` fired from
another loopback address (127.0.0.2) at the study while its participants answer, once
with the rate limits alone and once with the study's capacity set as a crowd study
would set it (max_concurrent = participants + `--spare`); the baseline again (drift).
The wait per answer runs from the answer POST to the next query being ready.
"""

from __future__ import annotations

import argparse
import os
import platform
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import httpx
import numpy as np

from server.settings import Settings
from server.simulate import Behaviour, SessionRun, simulate
from tests.support.harness import Served, serve_subprocess

FLOOD_ADDRESS = "127.0.0.2"
"""The flood's source address: loopback, but not the participants' 127.0.0.1."""
GOAL_RATIO = 1.2
"""The criterion: the flooded p95 wait at most 20 % above the unloaded one."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--participants", type=int, default=4, help="people in the study")
    parser.add_argument("--steps", type=int, default=10, help="feedback steps per person")
    parser.add_argument("--flood-joins", type=int, default=500)
    parser.add_argument("--flood-seconds", type=float, default=10.0)
    parser.add_argument("--spare", type=int, default=0, help="places beyond the participants")
    parser.add_argument("--decide-s", type=float, default=0.5)
    parser.add_argument("--render-workers", type=int, default=2)


def _p(x: list[float], q: float) -> float | None:
    return round(float(np.percentile(x, q)), 4) if x else None


def _flood(url: str, study: str, joins: int, seconds: float) -> dict[str, Any]:
    """`joins` joins spread evenly over `seconds`, from FLOOD_ADDRESS, 8 at a time."""
    statuses: Counter[int] = Counter()
    latencies: list[float] = []
    lock = threading.Lock()
    transport = httpx.HTTPTransport(local_address=FLOOD_ADDRESS)
    t0 = time.perf_counter()
    with httpx.Client(base_url=url, transport=transport, timeout=30.0) as client:

        def one(i: int) -> None:
            delay = t0 + i * seconds / joins - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            sent = time.perf_counter()
            r = client.post(f"/api/v1/studies/{study}/join", json={})
            with lock:
                statuses[r.status_code] += 1
                latencies.append(time.perf_counter() - sent)

        with ThreadPoolExecutor(8) as pool:
            list(pool.map(one, range(joins)))
    return {
        "joins": joins,
        "seconds": round(time.perf_counter() - t0, 2),
        "statuses": {str(k): v for k, v in sorted(statuses.items())},
        "sessions_made": statuses[201],
        "reply_p50_ms": round(1000 * float(np.percentile(latencies, 50)), 1),
        "reply_p95_ms": round(1000 * float(np.percentile(latencies, 95)), 1),
    }


def _phase(
    srv: Served,
    name: str,
    study: dict[str, Any],
    args: argparse.Namespace,
    flood: bool,
) -> tuple[dict[str, Any], list[float]]:
    sid = srv.create_study({**study, "name": f"flood bench: {name}"})
    behaviour = Behaviour(watch=True, decide_s=args.decide_s)
    out: dict[str, Any] = {"phase": name}
    n = args.participants
    t0 = time.perf_counter()
    with ThreadPoolExecutor(1) as side:
        people = side.submit(
            simulate, srv.url, sid, "perfect", srv.token, n, n, seed=7, behaviour=behaviour
        )
        if flood:
            time.sleep(1.0)  # the participants are in the study first
            out["flood"] = _flood(srv.url, sid, args.flood_joins, args.flood_seconds)
        runs: list[SessionRun] = people.result()
    waits = [w for r in runs for w in r.feedback_waits + r.preference_waits]
    out.update(
        answers=sum(r.answers for r in runs),
        errors=sum(r.error is not None for r in runs),
        p50_wait_s=_p(waits, 50),
        p95_wait_s=_p(waits, 95),
        seconds=round(time.perf_counter() - t0, 1),
    )
    print(f"bench flood: {out}", flush=True)
    return out, waits


def run(args: argparse.Namespace) -> dict[str, Any]:
    from bench.api import _models_dir

    models = _models_dir()
    study: dict[str, Any] = {
        "task": "wipe",
        "mode": "feedback",
        "grid_rows": 3,
        "grid_cols": 3,
        "budget": args.steps,
        "seed": 0,
    }
    capped = {**study, "limits": {"max_concurrent": args.participants + args.spare}}
    t0 = time.perf_counter()
    serve_args = ("--no-pretrain", "--render-workers", str(args.render_workers))
    with serve_subprocess(models_dir=models, serve_args=serve_args) as srv:
        base1, w1 = _phase(srv, "unloaded", study, args, flood=False)
        capped_out, wc = _phase(srv, "flood, capacity set", capped, args, flood=True)
        base2, w2 = _phase(srv, "unloaded again", study, args, flood=False)
        rate_out, wr = _phase(srv, "flood, rate limits alone", study, args, flood=True)
    unloaded = _p(w1 + w2, 95)
    flooded = _p(wc, 95)
    rate_only = _p(wr, 95)
    defaults = Settings()
    return {
        "unloaded_p95_wait_s": unloaded,
        "flood_p95_wait_s": flooded,
        "flood_ratio": round(flooded / unloaded, 3) if flooded and unloaded else None,
        "flood_within_20_percent": bool(flooded and unloaded and flooded <= GOAL_RATIO * unloaded),
        "rate_limits_alone_p95_wait_s": rate_only,
        "rate_limits_alone_ratio": round(rate_only / unloaded, 3)
        if rate_only and unloaded
        else None,
        "phases": [base1, capped_out, base2, rate_out],
        "join_limits": {
            "burst_per_address": defaults.join_burst_per_address,
            "per_minute_per_address": defaults.join_per_minute_per_address,
            "burst_global": defaults.join_burst_global,
            "per_minute_global": defaults.join_per_minute_global,
            "study_max_concurrent": args.participants + args.spare,
        },
        "config": {
            "study": "wipe feedback, 3x3 grid, perfect teacher",
            "participants": args.participants,
            "steps": args.steps,
            "decide_s": args.decide_s,
            "render_workers": args.render_workers,
            "flood": f"{args.flood_joins} joins in {args.flood_seconds} s from {FLOOD_ADDRESS}",
            "models": "default models dir" if models is not None else "none (expert P)",
            "unloaded": "both unloaded phases' waits together",
        },
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "seconds": round(time.perf_counter() - t0, 1),
    }
