"""Several real processes on one database: `coachlab serve --no-workers` servers, `coachlab
worker KIND` workers, simulated participants over HTTP, and the exactly-once audit.

Used by the PostgreSQL scale test (2 servers, 2 workers of each kind) and the fault
tests (kill -9 of the server and of each worker under load).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import random
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import httpx
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.bootstrap import bootstrap, migrate
from server.db import make_engine, make_session_factory
from server.models import Answer, Job, ModelVersion, Query, StudySession
from server.settings import Settings
from server.statuses import JobKind, JobStatus, SessionStatus
from tests.support.harness import free_port, reap, serve_env

TOKEN = "cluster-researcher-token-0123456789"
KINDS = ("render", "coach", "sysid")


@dataclass
class Proc:
    name: str
    argv: list[str]
    log: Path
    port: int | None = None
    popen: subprocess.Popen[bytes] | None = None
    kills: int = 0


class Cluster:
    """Processes against one database; `start()`, `kill(name)` (SIGKILL) and `restart`."""

    def __init__(
        self,
        root: Path,
        database_url: str,
        servers: int = 1,
        workers: int = 1,
        lease_s: float = 3.0,
    ) -> None:
        self.root = root
        self.settings = Settings(
            environment="test",
            database_url=database_url,
            data_dir=root / "data",
            models_dir=root / "models",
            researcher_token=TOKEN,
            job_lease_s=lease_s,
        )
        self.env = {
            **serve_env(root, TOKEN, database_url),
            "COACHLAB_JOB_LEASE_S": str(lease_s),
            "COACHLAB_WORKER_POLL_S": "0.05",
            "PYTHONUNBUFFERED": "1",
        }
        cli = [sys.executable, "-m", "coachlab.cli"]
        self.procs: dict[str, Proc] = {}
        for i in range(servers):
            port = free_port()
            argv = [*cli, "serve", "--no-workers", "--no-pretrain", "--host", "127.0.0.1"]
            argv += ["--port", str(port)]
            self.procs[f"server{i}"] = Proc(f"server{i}", argv, root / f"server{i}.log", port)
        for kind in KINDS:
            for i in range(workers):
                name = f"{kind}{i}"
                self.procs[name] = Proc(name, [*cli, "worker", kind], root / f"{name}.log")
        self.factory: sessionmaker[Session] | None = None

    @property
    def urls(self) -> list[str]:
        return [f"http://127.0.0.1:{p.port}" for p in self.procs.values() if p.port]

    def start(self) -> Cluster:
        (self.root / "models").mkdir(parents=True, exist_ok=True)
        migrate(self.settings)  # once, before several servers would race to do it
        self.engine = make_engine(self.settings)
        self.factory = make_session_factory(self.engine)
        bootstrap(self.settings, self.factory)
        for p in self.procs.values():
            self._spawn(p)
        for p in self.procs.values():
            self._wait_up(p)
        return self

    def _spawn(self, p: Proc) -> None:
        with p.log.open("ab") as out:
            p.popen = subprocess.Popen(p.argv, env=self.env, stdout=out, stderr=subprocess.STDOUT)

    def _wait_up(self, p: Proc, timeout: float = 90.0) -> None:
        deadline = time.monotonic() + timeout
        marker = "CoachLab at" if p.port else "polling"
        while time.monotonic() < deadline:
            assert p.popen is not None
            if p.popen.poll() is not None:
                raise RuntimeError(f"{p.name} exited {p.popen.returncode}:\n{p.log.read_text()}")
            if p.port:
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(f"http://127.0.0.1:{p.port}/api/v1/health", timeout=1).is_success:
                        return
            elif p.log.read_text(errors="replace").count(marker) > p.kills:
                return
            time.sleep(0.1)
        raise RuntimeError(f"{p.name} did not come up:\n{p.log.read_text()}")

    def kill(self, name: str) -> None:
        """SIGKILL `name` (first waiting for it to be up, if it is still restarting)."""
        p = self.procs[name]
        self._wait_up(p)
        assert p.popen is not None
        os.kill(p.popen.pid, signal.SIGKILL)
        p.popen.wait()
        p.kills += 1

    def restart(self, name: str, wait: bool = True) -> None:
        p = self.procs[name]
        self._spawn(p)
        if wait:
            self._wait_up(p)

    def wait_all_up(self) -> None:
        for p in self.procs.values():
            self._wait_up(p)

    def stop(self) -> None:
        for p in self.procs.values():
            if p.popen is not None and p.popen.poll() is None:
                p.popen.terminate()
        for p in self.procs.values():
            if p.popen is not None:
                reap(p.popen)
        if self.factory is not None:
            self.engine.dispose()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        """Print the processes' logs if the block failed; stop them either way."""
        try:
            if exc_type is not None:
                print(self.logs())
        finally:
            self.stop()

    def logs(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.log.read_text()[-3000:]}" for p in self.procs.values())

    def create_study(self, body: dict[str, Any]) -> str:
        r = httpx.post(
            f"{self.urls[0]}/api/v1/studies",
            json=body,
            headers={"Authorization": f"Bearer {TOKEN}"},
            timeout=30,
        )
        r.raise_for_status()
        sid: str = r.json()["id"]
        return sid


# -- simulated participants -----------------------------------------------------------------


@dataclass
class ParticipantRun:
    session_id: str = ""
    acked: dict[str, str] = field(default_factory=dict)
    """answer id -> query id, for every answer the server acknowledged (200/201)."""
    complete: bool = False
    retries: int = 0
    error: str | None = None


class ThreadGroup:
    """Daemon threads started and joined together; a subclass fills `threads`."""

    threads: list[threading.Thread]

    def start(self) -> Self:
        for t in self.threads:
            t.start()
        return self

    def join(self, timeout: float) -> None:
        """Wait for them all, `timeout` seconds in all."""
        deadline = time.monotonic() + timeout
        for t in self.threads:
            t.join(max(0.0, deadline - time.monotonic()))


class Participants(ThreadGroup):
    """`n` participants in threads; each request goes to a random server; retried on
    connection errors and 5xx with the same answer id (so never lost, never doubled).
    With `until`, each thread starts a new session after finishing one until it is set."""

    def __init__(
        self,
        urls: list[str],
        study: str,
        n: int,
        seed: int = 0,
        until: threading.Event | None = None,
    ) -> None:
        self.urls = urls
        self.study = study
        self.until = until
        self.runs: list[ParticipantRun] = []
        self._lock = threading.Lock()
        self.threads = [
            threading.Thread(target=self._loop, args=(seed + 1000 * i,), daemon=True)
            for i in range(n)
        ]

    def _loop(self, seed: int) -> None:
        while True:
            run = ParticipantRun()
            with self._lock:
                self.runs.append(run)
            self._run(run, seed)
            seed += 1
            if self.until is None or self.until.is_set() or run.error:
                return

    def _req(
        self, run: ParticipantRun, rng: random.Random, method: str, path: str, **kw: Any
    ) -> httpx.Response:
        for _ in range(600):
            url = rng.choice(self.urls)
            try:
                r = httpx.request(method, url + path, timeout=15, **kw)
                if r.status_code < 500:
                    return r
            except httpx.HTTPError:
                pass
            run.retries += 1
            time.sleep(0.1)
        raise RuntimeError(f"{method} {path}: no server answered")

    def _run(self, run: ParticipantRun, seed: int) -> None:
        rng = random.Random(seed)
        try:
            r = self._req(run, rng, "POST", f"/api/v1/studies/{self.study}/join", json={})
            r.raise_for_status()
            run.session_id = r.json()["session_id"]
            me = {"Authorization": f"Bearer {r.json()['token']}"}
            deadline = time.monotonic() + 600
            while time.monotonic() < deadline:
                r = self._req(run, rng, "GET", "/api/v1/session/next", headers=me)
                r.raise_for_status()
                nxt = r.json()
                if nxt["status"] == "complete":
                    run.complete = True
                    return
                if nxt["status"] != "ready":
                    time.sleep(0.05)
                    continue
                q = nxt["query"]
                body: dict[str, Any] = {"answer_id": uuid.uuid4().hex, "query_id": q["id"]}
                if q["kind"] == "feedback":
                    body["feedback"] = rng.choice((-1, 0, 1))
                elif rng.random() < 0.8:
                    clip = rng.choice(q["clips"])["id"]
                    body["preference"] = {"kind": "choice", "clip_id": clip}
                else:
                    body["preference"] = {"kind": rng.choice(("tie", "cant_tell"))}
                r = self._req(run, rng, "POST", "/api/v1/session/answers", headers=me, json=body)
                if r.status_code not in (200, 201):
                    run.error = f"answer refused: {r.status_code} {r.text}"
                    return
                run.acked[body["answer_id"]] = q["id"]
            run.error = "timed out"
        except Exception as err:
            run.error = repr(err)


# -- the audit ------------------------------------------------------------------------------


def wait_applied(factory: sessionmaker[Session], timeout: float = 120.0) -> None:
    """Until every answer's update is applied and no job is queued or running."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with factory() as db:
            pending = db.scalar(
                select(func.count()).select_from(Answer).where(Answer.applied_at.is_(None))
            )
            busy = db.scalar(
                select(func.count())
                .select_from(Job)
                .where(
                    Job.status.in_((JobStatus.QUEUED, JobStatus.RUNNING)),
                    Job.kind != JobKind.RENDER,
                )
            )
        if not pending and not busy:
            return
        time.sleep(0.2)
    raise AssertionError(f"updates not applied in {timeout}s: {pending} answers, {busy} jobs")


def audit(
    factory: sessionmaker[Session], runs: list[ParticipantRun], budget: int
) -> dict[str, int]:
    """Every acknowledged answer stored exactly once, every update applied exactly once,
    unbroken model-version chains, every session complete. Returns counts."""
    acked = {a: q for r in runs for a, q in r.acked.items()}
    with factory() as db:
        answers = {a.id: a for a in db.scalars(select(Answer))}
        for aid, qid in acked.items():
            assert aid in answers, f"acknowledged answer {aid} lost"
            assert answers[aid].query_id == qid
        assert set(answers) == set(acked), "answers stored that were never acknowledged"
        per_query = db.execute(select(Answer.query_id, func.count()).group_by(Answer.query_id))
        assert all(n == 1 for _, n in per_query), "a query with two answers"
        versions = list(db.scalars(select(ModelVersion).order_by(ModelVersion.id)))
        by_answer: dict[str, int] = {}
        for mv in versions:
            if mv.answer_id is not None:
                by_answer[mv.answer_id] = by_answer.get(mv.answer_id, 0) + 1
        for aid, a in answers.items():
            assert by_answer.get(aid) == 1, f"answer {aid} applied {by_answer.get(aid, 0)} times"
            assert a.applied_at is not None
        chains: dict[tuple[str, str], list[ModelVersion]] = {}
        for mv in versions:
            chains.setdefault((mv.session_id, mv.kind), []).append(mv)
        for (sid, kind), chain in chains.items():
            chain.sort(key=lambda m: m.number)
            assert [m.number for m in chain] == list(range(len(chain))), (sid, kind)
            assert chain[0].parent_id is None and chain[0].answer_id is None
            for prev, mv in itertools.pairwise(chain):
                assert mv.parent_id == prev.id, f"broken chain {sid}/{kind} at {mv.number}"
                a = answers[str(mv.answer_id)]
                q = db.get(Query, a.query_id)
                assert q is not None and q.model_version_id == prev.id, "planned by wrong version"
        for r in runs:
            assert r.error is None and r.complete, r.error
            s = db.get(StudySession, r.session_id)
            assert s is not None and s.status == SessionStatus.COMPLETE and s.answered == budget
            assert len(r.acked) == budget
        failed = db.scalar(
            select(func.count()).select_from(Job).where(Job.status == JobStatus.FAILED)
        )
        assert failed == 0, "failed jobs"
        claimers = {
            kind: len(set(db.scalars(select(Job.claimed_by).where(Job.kind == kind))))
            for kind in KINDS
        }
    return {
        "answers": len(answers),
        "versions": len(versions),
        "retries": sum(r.retries for r in runs),
        **{f"claimers_{k}": v for k, v in claimers.items()},
    }


def small_both_study(name: str, budget: int) -> dict[str, Any]:
    """A cheap interleaved study (2x2 grid, short clips, fixed φ) for multi-process tests."""
    return {
        "name": name,
        "task": "wipe",
        "mode": "both",
        "grid_rows": 2,
        "grid_cols": 2,
        "episode_steps": 4,
        "budget": budget,
        "clip_ticks": 10,
        "sampling": "uniform",
        "true_phi": {"kind": "fixed", "value": 0.84},
    }
