"""Answer-post load: N participants posting answers for T seconds (answers/s, p50/p99, lost).

A real `coachlab serve --no-workers` process on SQLite (or PostgreSQL) is loaded by N
concurrent simulated participants over HTTP. Rendering and model updates are excluded
by design: each session gets its queries pre-made as 'ready' in the store, so what is
measured is the answer path alone (auth, checks, insert of the answer and of its update
job, commit, reply). Each participant posts its next answer as soon as the previous one
is acknowledged (closed loop, optional think time); a connection error is retried with
the same answer id. Afterwards every acknowledged answer id is looked up in the store:
`lost` counts those missing.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from sqlalchemy import select

TOKEN = "bench-load-researcher-token-0123456789"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--participants", type=int, default=16, help="concurrent participants")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured duration")
    parser.add_argument("--database", choices=("sqlite", "postgres"), default="sqlite")
    parser.add_argument(
        "--database-url",
        default=None,
        help="an existing PostgreSQL URL (postgresql+psycopg://...; default: start a throwaway "
        "PostgreSQL 15 server, which needs its binaries installed)",
    )
    parser.add_argument("--think-ms", type=float, default=0.0, help="pause between answers")


def _start_postgres() -> Any:
    from tests.support.postgres import PostgresServer

    return PostgresServer().start()


def _seed_queries(url: str, sessions: list[str], per_session: int) -> None:
    """Make `per_session` ready (served) feedback queries for every session."""
    from server.db import make_engine, make_session_factory, transaction
    from server.models import Query, utcnow
    from server.settings import Settings

    engine = make_engine(Settings(environment="test", database_url=url, researcher_token=TOKEN))
    now = utcnow()
    with transaction(make_session_factory(engine)) as db:
        for sid in sessions:
            for i in range(per_session):
                db.add(
                    Query(
                        session_id=sid,
                        seq=i,
                        branch=0,
                        kind="feedback",
                        status="ready",
                        payload={"index": i},
                        truth={},
                        ready_at=now,
                        served_at=now,
                    )
                )
    with transaction(make_session_factory(engine)) as db:
        rows = db.execute(select(Query.session_id, Query.id).order_by(Query.seq)).all()
    engine.dispose()
    _QUERIES.clear()
    for sid, qid in rows:
        _QUERIES.setdefault(sid, []).append(qid)


_QUERIES: dict[str, list[str]] = {}


async def _participant(
    client: httpx.AsyncClient,
    token: str,
    queries: list[str],
    start: float,
    stop: float,
    think_s: float,
    out: dict[str, Any],
) -> None:
    me = {"Authorization": f"Bearer {token}"}
    for i, qid in enumerate(queries):
        now = time.perf_counter()
        if now >= stop:
            return
        if now < start and i > 0:  # warm-up answers (one per participant) end at `start`
            await asyncio.sleep(start - now)
        body = {"answer_id": uuid.uuid4().hex, "query_id": qid, "feedback": (i % 3) - 1}
        t0 = time.perf_counter()
        while True:
            try:
                r = await client.post("/api/v1/session/answers", json=body, headers=me)
                break
            except httpx.HTTPError:
                out["errors"] += 1
                await asyncio.sleep(0.05)
        dt = time.perf_counter() - t0
        if r.status_code in (200, 201):
            out["acked"].append(body["answer_id"])
            if t0 >= start:
                out["latencies"].append(dt)
        else:
            out["errors"] += 1
        if think_s > 0:
            await asyncio.sleep(think_s)


async def _load(url: str, tokens: dict[str, str], seconds: float, think_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {"acked": [], "latencies": [], "errors": 0}
    limits = httpx.Limits(max_connections=len(tokens), max_keepalive_connections=len(tokens))
    async with httpx.AsyncClient(base_url=url, timeout=30.0, limits=limits) as client:
        start = time.perf_counter() + 1.0  # one warm-up answer each, then measure
        stop = start + seconds
        await asyncio.gather(
            *(
                _participant(client, tok, _QUERIES[sid], start, stop, think_s, out)
                for sid, tok in tokens.items()
            )
        )
    out["elapsed"] = seconds
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    from tests.support.harness import serve_subprocess

    n = int(args.participants)
    pg = None
    with tempfile.TemporaryDirectory(prefix="coachlab-load-") as tmp:
        root = Path(tmp)
        if args.database == "postgres":
            if args.database_url:
                url = args.database_url
            else:
                pg = _start_postgres()
                url = pg.url
        else:
            (root / "data").mkdir(parents=True, exist_ok=True)
            url = f"sqlite:///{root / 'data' / 'coachlab.db'}"
        try:
            with serve_subprocess(
                root,
                token=TOKEN,
                extra_env={"COACHLAB_DATABASE_URL": url},
                serve_args=("--no-pretrain", "--no-workers"),
            ) as srv:
                with srv.client() as c:
                    study = c.post(
                        "/api/v1/studies",
                        json={
                            "name": "load",
                            "task": "wipe",
                            "mode": "feedback",
                            "grid_rows": 2,
                            "grid_cols": 2,
                            "budget": 2000,
                        },
                    )
                    study.raise_for_status()
                    tokens: dict[str, str] = {}
                    for _ in range(n):
                        j = c.post(f"/api/v1/studies/{study.json()['id']}/join", json={})
                        j.raise_for_status()
                        tokens[j.json()["session_id"]] = j.json()["token"]
                per = min(2000, math.ceil(1500 * args.seconds / n) + 2)
                _seed_queries(url, list(tokens), per)
                res = asyncio.run(_load(srv.url, tokens, args.seconds, args.think_ms / 1000))
            lost = _lost(url, res["acked"])
        finally:
            if pg is not None:
                pg.stop()
    lat_ms = np.asarray(res["latencies"]) * 1000
    return {
        "database": args.database,
        "participants": n,
        "seconds": args.seconds,
        "think_ms": args.think_ms,
        "answers": len(lat_ms),
        "answers_per_s": round(len(lat_ms) / res["elapsed"], 1),
        "p50_ms": round(float(np.percentile(lat_ms, 50)), 2) if len(lat_ms) else None,
        "p99_ms": round(float(np.percentile(lat_ms, 99)), 2) if len(lat_ms) else None,
        "max_ms": round(float(lat_ms.max()), 2) if len(lat_ms) else None,
        "errors": res["errors"],
        "acknowledged": len(res["acked"]),
        "lost": lost,
        "note": "answer posts only: queries pre-made, no rendering or model updates",
    }


def _lost(url: str, acked: list[str]) -> int:
    from server.db import make_engine, make_session_factory
    from server.models import Answer
    from server.settings import Settings

    engine = make_engine(Settings(environment="test", database_url=url, researcher_token=TOKEN))
    with make_session_factory(engine)() as db:
        stored = set(db.scalars(select(Answer.id)))
    engine.dispose()
    return sum(1 for a in acked if a not in stored) + (len(acked) - len(set(acked)))
