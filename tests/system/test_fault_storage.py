"""Storage fault: the clip directory stops taking writes for a few seconds mid-session.

A real `coachlab serve` (API, COACH and SI threads, 2 render worker processes) on SQLite,
participants driving sessions through the API. Once each has answered, the clip
directory is swapped for a regular FILE (root ignores chmod, not this: every clip write
fails with NotADirectoryError or FileExistsError), held until render jobs have used up a
round of attempts and are cooling down and a participant was told why, then put back.
Without a restart every session completes, nothing acknowledged is lost or doubled (the
exactly-once audit of the kill test), GET next said why while it waited (503 with the
reason, never "rendering" for a failed query), and each participant's join, sent twice
as if its reply had been lost, made one session.
"""

from __future__ import annotations

import random
import secrets
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import func, select

from server.db import make_engine, make_session_factory
from server.models import Job, StudySession
from server.settings import Settings
from server.statuses import JobStatus
from tests.support.cluster import (
    ParticipantRun,
    ThreadGroup,
    audit,
    small_both_study,
    wait_applied,
)
from tests.support.harness import serve_subprocess

BUDGET = 6
PARTICIPANTS = 3
OUTAGE_MIN_S = 4.0
OUTAGE_MAX_S = 40.0
RETRIES = {  # a short round and cool-down, so the test sees both within a few seconds
    "COACHLAB_JOB_ATTEMPTS": "3",
    "COACHLAB_JOB_RETRY_BASE_S": "1",
    "COACHLAB_JOB_COOLDOWN_S": "3",
    "COACHLAB_WORKER_POLL_S": "0.05",
}
TOKEN = "storage-fault-researcher-token-0123456789"


@dataclass
class Run(ParticipantRun):
    held: list[tuple[float, int, str]] = field(default_factory=list)
    """(time, status, detail) of each 500/503 GET next answered."""
    ready_at: list[float] = field(default_factory=list)
    """When each query came back ready."""


class People(ThreadGroup):
    """Participants in threads: join twice with one key (the first reply 'lost'), then
    answer every ready query; a 503 is waited out as its Retry-After says."""

    def __init__(self, url: str, study: str, n: int) -> None:
        self.url = url
        self.study = study
        self.runs = [Run() for _ in range(n)]
        self.threads = [
            threading.Thread(target=self._run, args=(r, i), daemon=True)
            for i, r in enumerate(self.runs)
        ]

    def _run(self, run: Run, seed: int) -> None:
        rng = random.Random(seed)
        try:
            with httpx.Client(base_url=self.url, timeout=30) as c:
                join = f"/api/v1/studies/{self.study}/join"
                key = secrets.token_hex(16)
                lost = c.post(join, json={"join_key": key})  # its reply never arrives
                assert lost.status_code == 201, lost.text
                r = c.post(join, json={"join_key": key})
                assert r.status_code == 200 and r.json() == lost.json(), r.text
                run.session_id = r.json()["session_id"]
                me = {"Authorization": f"Bearer {r.json()['token']}"}
                self._answer_all(c, run, me, rng)
        except Exception as err:
            run.error = repr(err)

    def _answer_all(
        self, c: httpx.Client, run: Run, me: dict[str, str], rng: random.Random
    ) -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            r = c.get("/api/v1/session/next", params={"wait_s": 2}, headers=me)
            if r.status_code in (500, 503):
                run.held.append((time.monotonic(), r.status_code, r.json()["detail"]))
                run.retries += 1
                time.sleep(min(float(r.headers.get("Retry-After", 1)), 1.0))
                continue
            r.raise_for_status()
            nxt = r.json()
            if nxt["status"] == "complete":
                run.complete = True
                return
            if nxt["status"] != "ready":
                continue  # the long-poll already waited
            run.ready_at.append(time.monotonic())
            q = nxt["query"]
            body: dict[str, Any] = {"answer_id": uuid.uuid4().hex, "query_id": q["id"]}
            if q["kind"] == "feedback":
                body["feedback"] = rng.choice((-1, 0, 1))
            else:
                body["preference"] = {"kind": "choice", "clip_id": rng.choice(q["clips"])["id"]}
            r = c.post("/api/v1/session/answers", headers=me, json=body)
            if r.status_code not in (200, 201):
                run.error = f"answer refused: {r.status_code} {r.text}"
                return
            run.acked[body["answer_id"]] = q["id"]
        run.error = "timed out"


def _cooling(db_path: Path) -> int:
    """Failed jobs waiting out a cool-down (a plain WAL read: no lock taken)."""
    with sqlite3.connect(db_path, timeout=5) as conn:
        (n,) = conn.execute(
            "SELECT count(*) FROM jobs WHERE status = 'failed' AND retry_at IS NOT NULL"
        ).fetchone()
    return int(n)


def _wait(what: str, until: Any, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not until():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_clip_storage_outage_mid_session(tmp_path: Path) -> None:
    t0 = time.monotonic()
    with serve_subprocess(root=tmp_path, token=TOKEN, extra_env=RETRIES) as srv:
        started = time.monotonic() - t0
        data = tmp_path / "data"
        db_path = data / "coachlab.db"
        # MP4 clips: they are the files the outage takes away (a browser study's state
        # clips live in the database, with the rest of the store).
        study = srv.create_study({**small_both_study("storage", BUDGET), "clips": "video"})
        people = People(srv.url, study, PARTICIPANTS).start()
        _wait("a first answer from everyone", lambda: all(r.acked for r in people.runs), 240)
        clips, away = data / "clips", data / "clips.away"
        clips.rename(away)
        clips.write_text("not a directory: every clip write fails")
        t_fault = time.monotonic()
        _wait(  # long enough for a round to fail and a participant to be told why
            "render jobs cooling down after a failed round, and a held-up participant",
            lambda: (
                time.monotonic() - t_fault >= OUTAGE_MIN_S
                and _cooling(db_path) > 0
                and any(r.held for r in people.runs)
            ),
            OUTAGE_MAX_S,
        )
        clips.unlink()
        away.rename(clips)
        t_back = time.monotonic()
        people.join(timeout=300)
        t_done = time.monotonic()
        errors = [r.error for r in people.runs if r.error]
        assert not errors, f"{errors}\n{srv.log.read_text()[-4000:]}"
        settings = Settings(
            environment="test",
            database_url=f"sqlite:///{db_path}",
            data_dir=data,
            researcher_token=TOKEN,
        )
        engine = make_engine(settings)
        factory = make_session_factory(engine)
        try:

            def settled() -> bool:
                with factory() as db:
                    return not db.scalar(
                        select(func.count()).select_from(Job).where(Job.status == JobStatus.FAILED)
                    )

            _wait("every failed job retried", settled, 120)
            wait_applied(factory, timeout=120)
            counts = audit(factory, list(people.runs), BUDGET)
            with factory() as db:
                sessions = db.scalar(select(func.count()).where(StudySession.study_id == study))
                retried = db.scalar(select(func.count()).select_from(Job).where(Job.attempts > 1))
        finally:
            engine.dispose()
    held = [h for r in people.runs for h in r.held]
    assert sessions == PARTICIPANTS, "a retried join made a second session"
    assert retried, "no job was retried: the fault did not hit"
    assert held, "no GET next said why its query was held up"
    assert all(code == 503 for _, code, _ in held), held  # retries left throughout
    assert all("could not be rendered" in d and "retrying at" in d for _, _, d in held), held
    assert all(t_fault <= t <= t_back + 30 for t, _, _ in held)
    # How long after the storage came back each held-up participant got a query again.
    recover = [
        min(t for t in r.ready_at if t > t_back) - t_back
        for r in people.runs
        if r.held and any(t > t_back for t in r.ready_at)
    ]
    print(
        f"storage fault: start {started:.1f} s, outage {t_back - t_fault:.1f} s, "
        f"sessions done {t_done - t_back:.1f} s after it, recovery per held participant "
        f"{[round(x, 1) for x in recover]} s, {len(held)} held replies, {retried} jobs "
        f"retried; {counts}"
    )
