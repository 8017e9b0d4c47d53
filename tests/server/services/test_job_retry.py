"""Failed jobs are retried with backoff, then after cool-downs, then only by an operator;
GET next says why a query is held up (503 while a retry is scheduled, 500 once none is
left) instead of answering "rendering" for ever."""

from __future__ import annotations

import re
import shutil
import sqlite3
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker

from coachlab.cli import main as coachlab_main
from server.db import transaction
from server.models import Job, utcnow
from server.services import jobs
from server.services.job_keys import JobKey, KeyKind
from server.services.jobs import RetryPolicy
from server.settings import Settings
from server.statuses import JobStatus
from tests.support.server import TOKEN, Workers, preference_study

TRACEBACK = (
    "Traceback (most recent call last):\n"
    '  File "/srv/coachlab/core/render/encode.py", line 362, in _open\n'
    "NotADirectoryError: [Errno 20] Not a directory: '/srv/data/clips/ab12.mp4'\n"
)


def test_the_schedule_backs_off_then_cools_down_then_gives_up() -> None:
    p = RetryPolicy(attempts=4, base_s=1, cap_s=3, cooldown_s=10, cooldown_cap_s=25, rounds=3)
    got = [p.delay(n) for n in range(1, p.max_attempts + 1)]
    assert got == [
        (False, 0.0),  # a crash or a blip: again at once
        (False, 1),
        (False, 2),
        (True, 10),  # round 1 over: failed, cooling down
        (False, 0.0),
        (False, 1),
        (False, 2),
        (True, 20),
        (False, 0.0),
        (False, 1),
        (False, 2),
        (True, None),  # 3 rounds: failed for good
    ]
    assert RetryPolicy(attempts=6, base_s=1, cap_s=3).delay(5) == (False, 3)  # capped
    assert RetryPolicy(cooldown_s=30, cooldown_cap_s=50).delay(2 * 5) == (True, 50)


def test_the_policy_comes_from_the_environment() -> None:
    env = {"COACHLAB_JOB_ATTEMPTS": "3", "COACHLAB_JOB_COOLDOWN_S": "2.5"}
    assert RetryPolicy.from_env(env) == RetryPolicy(attempts=3, cooldown_s=2.5)
    assert RetryPolicy.from_env({}) == RetryPolicy()
    with pytest.raises(ValueError, match="COACHLAB_JOB_ROUNDS"):
        RetryPolicy.from_env({"COACHLAB_JOB_ROUNDS": "many"})
    with pytest.raises(ValueError):
        RetryPolicy(attempts=0)


def test_short_error_is_the_last_line_without_paths() -> None:
    assert jobs.short_error(TRACEBACK) == "NotADirectoryError: [Errno 20] Not a directory: '…'"
    assert jobs.short_error(TRACEBACK, paths=True).endswith("'/srv/data/clips/ab12.mp4'")
    assert jobs.short_error(None) == "unknown error"
    assert len(jobs.short_error("x" * 5000)) == 200


def _session(client: TestClient, researcher: dict[str, str]) -> tuple[str, dict[str, str]]:
    study = client.post(
        "/api/v1/studies", json=preference_study(clips="video"), headers=researcher
    ).json()
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={})
    assert r.status_code == 201
    return r.json()["session_id"], {"Authorization": f"Bearer {r.json()['token']}"}


def _probe(db: Session, sid: str) -> int:
    """A job of a kind no worker claims (with a key that parses)."""
    key = JobKey.answer(f"probe-{sid}")
    jobs.enqueue(db, "probe", sid, key, {})
    job = db.scalar(select(Job).where(Job.dedupe_key == key.render()))
    assert job is not None
    return job.id


def _job(factory: sessionmaker[Session], job_id: int) -> Job:
    """The job as it stands now, read in a session of its own."""
    with factory() as db:
        job = db.get(Job, job_id)
        assert job is not None
        return job


def _backdate(factory: sessionmaker[Session], job_id: int) -> None:
    """Let the job's wait run out now (instead of sleeping through it)."""
    with transaction(factory) as db:
        past = utcnow() - timedelta(seconds=1)
        db.execute(update(Job).where(Job.id == job_id).values(retry_at=past))


def test_a_failing_job_waits_out_its_backoff_and_cool_down(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(
        jobs, "POLICY", RetryPolicy(attempts=3, base_s=60, cooldown_s=600, rounds=2)
    )
    sid, _ = _session(client, researcher)
    with transaction(factory) as db:
        jid = _probe(db, sid)

    def attempt() -> Job | None:
        with transaction(factory) as db:
            job = jobs.claim(db, "probe", "w", 60.0)
            if job is not None:
                jobs.fail(db, job.id, TRACEBACK, "w")
                db.flush()
                db.expunge(job)
            return job

    statuses = []
    for r in range(2):  # rounds
        for n in range(3):
            job = attempt()
            assert job is not None and job.id == jid, f"attempt {n} not claimable"
            statuses.append(job.status)
            if n == 0:
                continue  # the first retry is due at once
            assert attempt() is None, "claimed during its backoff / cool-down (or for good)"
            if (r, n) != (1, 2):
                _backdate(factory, jid)
    job = _job(factory, jid)
    assert job.status == JobStatus.FAILED and job.retry_at is None and job.attempts == 6
    assert statuses == [
        JobStatus.QUEUED,
        JobStatus.QUEUED,
        JobStatus.FAILED,
        JobStatus.QUEUED,
        JobStatus.QUEUED,
        JobStatus.FAILED,
    ]
    with transaction(factory) as db:
        again = jobs.requeue_failed(db, session_id=sid)
        assert [j.id for j in again] == [jid]
    with transaction(factory) as db:
        job = jobs.claim(db, "probe", "w", 60.0)
        assert job is not None and job.id == jid and job.attempts == 1
        jobs.finish(job)
    job = _job(factory, jid)
    assert job.status == JobStatus.DONE and job.error is None


def test_fail_leaves_a_job_another_worker_holds(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    sid, _ = _session(client, researcher)
    with transaction(factory) as db:
        jid = _probe(db, sid)
        assert jobs.claim(db, "probe", "old", 60.0) is not None
    with transaction(factory) as db:  # its lease ran out and a second worker took it
        db.execute(update(Job).where(Job.id == jid).values(claimed_by="new"))
    with transaction(factory) as db:
        jobs.fail(db, jid, TRACEBACK, "old")
    job = _job(factory, jid)
    assert job.status == JobStatus.RUNNING and job.error is None


def test_stalls_name_only_what_the_next_query_waits_for(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    sid, _ = _session(client, researcher)
    later = utcnow() + timedelta(seconds=30)
    keys = {
        "ahead": JobKey.feedback_ahead(sid, 0),  # speculative: holds up nothing
        "other_step": JobKey.feedback_branch(sid, 5, 1),  # another query
        "this_step": JobKey.feedback_branch(sid, 0, 2),
        "answer": JobKey.answer("a-0123456789"),
    }
    with transaction(factory) as db:
        for name, key in keys.items():
            jobs.enqueue(db, "probe", sid, key, {})
            db.execute(
                update(Job)
                .where(Job.dedupe_key == key.render())
                .values(error=TRACEBACK, retry_at=later + timedelta(seconds=len(name)))
            )
    with factory() as db:
        got = jobs.stalls(db, sid, 0)
    assert [s.kind for s in got] == [KeyKind.ANSWER, KeyKind.FEEDBACK_BRANCH]  # by retry time
    assert got[0].error.startswith("NotADirectoryError") and got[0].retry_at is not None
    with transaction(factory) as db:  # due now: about to be retried, so not held up
        db.execute(update(Job).where(Job.session_id == sid).values(retry_at=utcnow()))
    with factory() as db:
        assert jobs.stalls(db, sid, 0) == []


def test_queue_peek_skips_jobs_not_due(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    settings: Settings,
) -> None:
    if not settings.is_sqlite:
        pytest.skip("the queue peek is SQLite's")
    sid, _ = _session(client, researcher)
    with transaction(factory) as db:
        jid = _probe(db, sid)
        db.execute(update(Job).where(Job.id == jid).values(retry_at=utcnow() + timedelta(hours=1)))
    peek = jobs.QueuePeek(settings.database_url, "probe")
    assert peek.usable and not peek.queued()
    _backdate(factory, jid)
    assert peek.queued()
    with transaction(factory) as db:  # failed, its cool-down over: due as well
        db.execute(update(Job).where(Job.id == jid).values(status=JobStatus.FAILED))
    assert peek.queued()
    with transaction(factory) as db:  # failed for good: not
        db.execute(update(Job).where(Job.id == jid).values(retry_at=None))
    assert not peek.queued()
    path = settings.database_url.removeprefix("sqlite:///")
    with sqlite3.connect(path) as conn:  # the stored text the peek compares with
        (stored,) = conn.execute("SELECT created_at FROM jobs WHERE id = ?", (jid,)).fetchone()
    assert str(stored)[10] == " " and len(str(stored)) == 26


def _break_clips(settings: Settings) -> Path:
    """Put a regular file where the clip directory is: every clip write fails."""
    root = settings.clip_root
    away = root.with_name("clips.away")
    root.mkdir(parents=True, exist_ok=True)
    root.rename(away)
    root.write_text("not a directory")
    return away


def _mend_clips(settings: Settings, away: Path) -> None:
    settings.clip_root.unlink()
    away.rename(settings.clip_root)


def test_next_says_why_a_query_is_held_up_until_an_operator_reruns_it(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    settings: Settings,
    workers: Workers,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    policy = RetryPolicy(attempts=2, cooldown_s=30, rounds=2)
    monkeypatch.setattr(jobs, "POLICY", policy)
    sid, me = _session(client, researcher)
    away = _break_clips(settings)
    workers.drain()  # the first version, then its clips: each fails twice, at once
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 503, r.text
    detail = r.json()["detail"]
    assert re.match(
        r"the clips for this query could not be rendered: (NotADirectory|FileExists)Error", detail
    ), detail
    assert "retrying at" in detail and str(settings.data_dir) not in detail
    assert 1 <= int(r.headers["Retry-After"]) <= 30
    # A long-poll does not hold a request that waits on a failed job.
    assert client.get("/api/v1/session/next?wait_s=5", headers=me).status_code == 503
    with factory() as db:
        render = list(db.scalars(select(Job).where(Job.session_id == sid, Job.kind == "render")))
        assert render and all(j.status == JobStatus.FAILED and j.retry_at for j in render)
    for job in render:
        _backdate(factory, job.id)
    workers.drain()  # round 2 fails too: no automatic retry left
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 500, r.text
    assert "no automatic retry is left after 4 attempts" in r.json()["detail"]
    assert "Retry-After" not in r.headers
    _mend_clips(settings, away)
    workers.drain()
    assert client.get("/api/v1/session/next", headers=me).status_code == 500  # still failed
    monkeypatch.setenv("COACHLAB_ENVIRONMENT", "test")
    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", TOKEN)
    capsys.readouterr()
    assert coachlab_main(["jobs", "retry", "--session", sid]) == 0
    out = capsys.readouterr().out
    assert f"{len(render)} failed job(s) re-queued" in out
    assert out.count("re-queued job ") == len(render) and "Error: [Errno" in out
    workers.drain()
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200 and r.json()["status"] == "ready"
    assert coachlab_main(["jobs", "retry", "--all-failed"]) == 0
    assert "0 failed job(s) re-queued" in capsys.readouterr().out
    shutil.rmtree(away, ignore_errors=True)
