"""Join flood: participants' p95 wait with and without a flood of joins from one address.

A real `coachlab serve` (fresh database, 2 render workers, the default join limits)
serves `--participants` simulated people who watch each clip and take `decide_s` more,
as `coachlab bench api` does. Phases, each on a fresh study of the same config, in
turn: unloaded; flooded, with the study's capacity set as a crowd study would set it
(max_concurrent = participants + `--spare`), `--rounds` times; then flooded with the
rate limits alone. A flood sends joins at `--flood-joins` / `--flood-seconds` a second
(500 in 10 s: 50 a second) from another loopback address (127.0.0.2; the last phase from
127.0.0.3, whose join bucket is still full) from a second after the participants joined
until the last of them is done, so every wait of a flooded phase is under the flood. The
flood's client runs on the same machine. The wait per answer runs from the answer POST
to the next query being ready.
"""

from __future__ import annotations

import argparse
import os
import platform
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from http.client import HTTPConnection, HTTPException
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from server.settings import Settings
from server.simulate import Behaviour, SessionRun, simulate
from tests.support.harness import Served, serve_subprocess

FLOOD_ADDRESS = "127.0.0.2"
"""The flood's source address: loopback, but not the participants' 127.0.0.1."""
RATE_FLOOD_ADDRESS = "127.0.0.3"
"""The last phase's: an address whose join bucket is full, as a new attacker's is."""
GOAL_RATIO = 1.2
"""The criterion: the flooded p95 wait at most 20 % above the unloaded one."""
PHASES = {
    "unloaded": "unloaded",
    "capacity": "flood, capacity set",
    "rate": "flood, rate limits alone",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--participants", type=int, default=4, help="people in the study")
    parser.add_argument("--steps", type=int, default=15, help="feedback steps per person")
    parser.add_argument("--flood-joins", type=int, default=500)
    parser.add_argument("--flood-seconds", type=float, default=10.0)
    parser.add_argument("--spare", type=int, default=0, help="places beyond the participants")
    parser.add_argument("--rounds", type=int, default=2, help="unloaded and flooded pairs")
    parser.add_argument("--decide-s", type=float, default=0.5)
    parser.add_argument("--render-workers", type=int, default=2)


def _p(x: list[float], q: float) -> float | None:
    return round(float(np.percentile(x, q)), 4) if x else None


def _flood(
    url: str, study: str, per_s: float, done: threading.Event, address: str
) -> dict[str, Any]:
    """Joins at `per_s` a second from `address` until `done`: 8 threads, each on its own
    keep-alive connection (a plain http.client one, so that the flood's own CPU on this
    shared machine stays small next to the server's)."""
    statuses: Counter[int] = Counter()
    latencies: list[float] = []
    lock = threading.Lock()
    local = threading.local()
    target = urlsplit(url)
    path = f"/api/v1/studies/{study}/join"

    def post() -> int:
        conn = getattr(local, "conn", None)
        if conn is None:
            conn = local.conn = HTTPConnection(
                str(target.hostname), target.port, timeout=30, source_address=(address, 0)
            )
        try:
            conn.request("POST", path, b"{}", {"Content-Type": "application/json"})
            r = conn.getresponse()
            r.read()
            return r.status
        except (OSError, HTTPException):
            conn.close()
            local.conn = None
            return 0  # no reply (counted as status 0)

    def one() -> None:
        sent = time.perf_counter()
        status = post()
        with lock:
            statuses[status] += 1
            latencies.append(time.perf_counter() - sent)

    t0 = time.perf_counter()
    with ThreadPoolExecutor(8) as pool:
        sent = 0
        while not done.is_set():
            delay = t0 + sent / per_s - time.perf_counter()
            if delay > 0:
                done.wait(delay)
                continue
            pool.submit(one)
            sent += 1
    seconds = time.perf_counter() - t0
    return {
        "from": address,
        "joins": sum(statuses.values()),
        "seconds": round(seconds, 2),
        "joins_per_s": round(sum(statuses.values()) / seconds, 1),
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
    flood: str | None,
) -> tuple[dict[str, Any], list[float]]:
    sid = srv.create_study({**study, "name": f"flood bench: {name}"})
    behaviour = Behaviour(watch=True, decide_s=args.decide_s)
    out: dict[str, Any] = {"phase": name}
    n = args.participants
    t0 = time.perf_counter()
    done = threading.Event()
    with ThreadPoolExecutor(1) as side:
        people = side.submit(
            simulate, srv.url, sid, "perfect", srv.token, n, n, seed=7, behaviour=behaviour
        )
        people.add_done_callback(lambda _: done.set())
        if flood is not None:
            time.sleep(1.0)  # the participants are in the study first
            per_s = args.flood_joins / args.flood_seconds
            out["flood"] = _flood(srv.url, sid, per_s, done, flood)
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
    phases: list[dict[str, Any]] = []
    waits: dict[str, list[float]] = {"unloaded": [], "capacity": [], "rate": []}
    plan: list[tuple[str, dict[str, Any], str | None]] = [
        ("unloaded", study, None),
        ("capacity", capped, FLOOD_ADDRESS),
    ] * args.rounds
    plan.append(("rate", study, RATE_FLOOD_ADDRESS))
    with serve_subprocess(models_dir=models, serve_args=serve_args) as srv:
        for n, (kind, body, flood) in enumerate(plan):
            name = f"{n + 1}: " + PHASES[kind]
            out, w = _phase(srv, name, body, args, flood)
            phases.append(out)
            waits[kind] += w
    unloaded, flooded, rate_only = (_p(waits[k], 95) for k in ("unloaded", "capacity", "rate"))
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
        "phases": phases,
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
            "flood": f"{args.flood_joins / args.flood_seconds:g} joins a second from one "
            "address, while the participants answer",
            "models": "default models dir" if models is not None else "none (expert P)",
            "pooled": f"each p95 over its phases' waits together ({args.rounds} rounds)",
        },
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "seconds": round(time.perf_counter() - t0, 1),
    }
