"""Exactly-once answers: acknowledged only after commit, idempotent retries, 409 for a
different second answer, atomic job claims, updates applied once, resume after a crash."""

from __future__ import annotations

import threading
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from datetime import timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select, update
from sqlalchemy.orm import ORMExecuteState, Session, sessionmaker

from server.app import create_app
from server.db import transaction
from server.models import Answer, Job, ModelVersion, utcnow
from server.services import jobs
from server.services.job_keys import JobKey
from server.settings import Settings
from server.statuses import JobStatus
from server.workers import runner
from server.workers.runner import Worker
from tests.support.server import Workers, feedback_study, join


@contextmanager
def _listening(factory: sessionmaker[Session], **listeners: Any) -> Iterator[None]:
    """Session events `name=fn` on `factory` for the block's duration."""
    for name, fn in listeners.items():
        event.listen(factory, name, fn)
    try:
        yield
    finally:
        for name, fn in listeners.items():
            event.remove(factory, name, fn)


def _count(factory: sessionmaker[Session], model: Any) -> int:
    with factory() as db:
        return db.scalar(select(func.count()).select_from(model)) or 0


def _join_new_study(client: TestClient, researcher: dict[str, str]) -> dict[str, str]:
    """A participant's headers, joined to a new feedback study."""
    study = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()
    return join(client, study["id"])


def _versions(db: Session, answer_id: object) -> list[ModelVersion]:
    """The model versions the update of `answer_id` made."""
    return list(db.scalars(select(ModelVersion).where(ModelVersion.answer_id == answer_id)))


@pytest.fixture
def open_query(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> tuple[dict[str, str], str]:
    me = _join_new_study(client, researcher)
    workers.drain()
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200
    return me, r.json()["query"]["id"]


@pytest.fixture
def lossy_client(settings: Settings, factory: sessionmaker[Session]) -> Iterator[TestClient]:
    with TestClient(create_app(settings, factory), raise_server_exceptions=False) as c:
        yield c


def test_acknowledged_only_after_commit(
    lossy_client: TestClient,
    open_query: tuple[dict[str, str], str],
    factory: sessionmaker[Session],
) -> None:
    me, qid = open_query
    body = {"answer_id": uuid.uuid4().hex, "query_id": qid, "feedback": 1}
    fail = {"before": True}

    def _mark(db: Session, _ctx: Any, _objs: Any) -> None:
        if any(isinstance(o, Answer) for o in db.new):  # an answer written as an object
            db.info["answer"] = True

    def _mark_insert(state: ORMExecuteState) -> None:  # ... or by an INSERT statement
        mapper = state.bind_mapper
        if state.is_insert and mapper is not None and mapper.class_ is Answer:
            state.session.info["answer"] = True

    def _boom(db: Session) -> None:
        pending = any(isinstance(o, Answer) for o in db.new)
        if fail["before"] and (db.info.pop("answer", False) or pending):
            fail["before"] = False
            raise RuntimeError("disk full")  # the commit fails: nothing may be acknowledged

    with _listening(factory, before_flush=_mark, do_orm_execute=_mark_insert, before_commit=_boom):
        r = lossy_client.post("/api/v1/session/answers", json=body, headers=me)
    assert r.status_code == 500
    assert _count(factory, Answer) == 0
    with factory() as db:
        assert db.scalar(select(Job).where(Job.dedupe_key == f"answer:{body['answer_id']}")) is None

    # The ack is lost after the commit (connection dropped): the retry replays it.
    lost = {"after": True}

    def _drop(db: Session) -> None:
        if lost["after"] and db.info.pop("answer", False):  # the commit that stored it
            lost["after"] = False
            raise RuntimeError("connection reset after commit")

    with _listening(factory, do_orm_execute=_mark_insert, after_commit=_drop):
        r = lossy_client.post("/api/v1/session/answers", json=body, headers=me)
    assert r.status_code == 500 and _count(factory, Answer) == 1
    first = lossy_client.post("/api/v1/session/answers", json=body, headers=me)
    again = lossy_client.post("/api/v1/session/answers", json=body, headers=me)
    assert first.status_code == again.status_code == 200 and first.json()["replayed"]
    assert first.json() == again.json()
    assert _count(factory, Answer) == 1


def test_retry_returns_original_and_different_answer_is_409(
    client: TestClient,
    open_query: tuple[dict[str, str], str],
    factory: sessionmaker[Session],
    workers: Workers,
) -> None:
    me, qid = open_query
    body = {"answer_id": uuid.uuid4().hex, "query_id": qid, "feedback": -1}
    r1 = client.post("/api/v1/session/answers", json=body, headers=me)
    assert r1.status_code == 201
    workers.drain()  # the update is applied in between: the replay is still the original
    r2 = client.post("/api/v1/session/answers", json=body, headers=me)
    assert r2.status_code == 200 and r2.json()["replayed"] is True
    same = ("answer_id", "query_id", "feedback", "received_at", "model_version_before")
    assert {k: r2.json()[k] for k in same} == {k: r1.json()[k] for k in same}
    for other in (
        {**body, "feedback": 1},  # same id, different content
        {**body, "answer_id": uuid.uuid4().hex},  # new id, same query
        {**body, "answer_id": uuid.uuid4().hex, "feedback": 0},
    ):
        r = client.post("/api/v1/session/answers", json=other, headers=me)
        assert r.status_code == 409, r.text
    nxt = client.get("/api/v1/session/next", headers=me).json()["query"]["id"]
    reuse = {"answer_id": body["answer_id"], "query_id": nxt, "feedback": 1}
    assert client.post("/api/v1/session/answers", json=reuse, headers=me).status_code == 409
    assert _count(factory, Answer) == 1
    with factory() as db:
        assert db.scalars(select(ModelVersion.answer_id)).all().count(body["answer_id"]) == 1


@pytest.mark.parametrize("same_id", [True, False], ids=["retries", "rivals"])
def test_concurrent_posts_store_one_answer(
    client: TestClient,
    open_query: tuple[dict[str, str], str],
    factory: sessionmaker[Session],
    same_id: bool,
) -> None:
    me, qid = open_query
    aid = uuid.uuid4().hex
    barrier = threading.Barrier(6)

    def post(i: int) -> int:
        body: dict[str, Any] = {"answer_id": aid if same_id else uuid.uuid4().hex, "query_id": qid}
        body["feedback"] = 1 if same_id else (i % 3) - 1
        barrier.wait()
        return client.post("/api/v1/session/answers", json=body, headers=me).status_code

    with ThreadPoolExecutor(6) as pool:
        codes = Counter(pool.map(post, range(6)))
    assert codes[201] == 1, codes
    assert codes[200 if same_id else 409] == 5, codes
    assert _count(factory, Answer) == 1
    with factory() as db:
        n = db.scalar(select(func.count()).select_from(Job).where(Job.dedupe_key.like("answer:%")))
        assert n == 1


def _probe_key(name: object) -> JobKey:
    """A key for the queue tests' "probe" jobs, which no worker claims."""
    return JobKey.answer(f"probe-{name}")


def _new_session(client: TestClient, researcher: dict[str, str]) -> str:
    """The id of a session in a new feedback study."""
    me = _join_new_study(client, researcher)
    sid: str = client.get("/api/v1/session", headers=me).json()["session_id"]
    return sid


def test_claims_are_atomic_under_concurrency(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    sid = _new_session(client, researcher)
    with transaction(factory) as db:
        for i in range(40):
            jobs.enqueue(db, "probe", sid, _probe_key(i), {})
    claimed: list[int] = []
    lock = threading.Lock()

    def work(n: int) -> None:
        while True:
            with transaction(factory) as db:
                job = jobs.claim(db, "probe", f"w{n}", 60.0)
                if job is None:
                    return
                jobs.finish(job)
                with lock:
                    claimed.append(job.id)

    threads = [threading.Thread(target=work, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(claimed) == 40 and len(set(claimed)) == 40


def test_skip_locked_claims_different_jobs(
    settings: Settings, client: TestClient, researcher: dict[str, str], factory: Any
) -> None:
    if settings.is_sqlite:
        pytest.skip("SQLite serialises claims with BEGIN IMMEDIATE; SKIP LOCKED is PostgreSQL")
    sid = _new_session(client, researcher)
    with transaction(factory) as db:
        for i in range(3):
            jobs.enqueue(db, "probe", sid, _probe_key(i), {})
    with factory() as a, factory() as b:
        ja = jobs.claim(a, "probe", "a", 60.0)  # held open: its row stays locked
        t0 = time.monotonic()
        jb = jobs.claim(b, "probe", "b", 60.0)
        assert ja is not None and jb is not None and ja.id != jb.id
        assert time.monotonic() - t0 < 1.0  # skipped, not waited on
        a.rollback()
        b.rollback()


def test_redelivered_update_is_applied_once(
    client: TestClient,
    open_query: tuple[dict[str, str], str],
    factory: sessionmaker[Session],
    workers: Workers,
) -> None:
    me, qid = open_query
    body = {"answer_id": uuid.uuid4().hex, "query_id": qid, "feedback": 1}
    assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201
    workers.drain()
    versions = _count(factory, ModelVersion)
    with transaction(factory) as db:  # the job comes back (a lost 'done', an operator retry)
        db.execute(
            update(Job)
            .where(Job.dedupe_key == f"answer:{body['answer_id']}")
            .values(status=JobStatus.QUEUED)
        )
    workers.drain()
    assert _count(factory, ModelVersion) == versions
    with factory() as db:
        assert len(_versions(db, body["answer_id"])) == 1


def test_update_crash_rolls_back_and_resumes(
    client: TestClient,
    open_query: tuple[dict[str, str], str],
    factory: sessionmaker[Session],
    settings: Settings,
    workers: Workers,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    me, qid = open_query
    body = {"answer_id": uuid.uuid4().hex, "query_id": qid, "feedback": 1}
    assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201
    from server.services import coach_updates

    real = coach_updates.coach_job

    def crash(db: Session, job: Job, s: Settings) -> None:
        real(db, job, s)  # wrote the new version, planned the next query...
        raise SystemError("worker died before commit")

    monkeypatch.setattr(coach_updates, "coach_job", crash)
    w = Worker("coach", settings, factory)
    assert w.run_once()
    with factory() as db:
        job = db.scalar(select(Job).where(Job.dedupe_key == f"answer:{body['answer_id']}"))
        assert job is not None and job.status == JobStatus.QUEUED and job.attempts == 1
        assert _versions(db, body["answer_id"]) == []
    monkeypatch.setattr(coach_updates, "coach_job", real)
    workers.drain()
    with factory() as db:
        assert len(_versions(db, body["answer_id"])) == 1
        a = db.get(Answer, body["answer_id"])
        assert a is not None and a.applied_at is not None
    nxt = client.get("/api/v1/session/next", headers=me).json()
    assert nxt["status"] == "ready" and nxt["query"]["model_version"] == 1


def test_render_lease_expires_for_a_dead_worker_only(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    settings: Settings,
) -> None:
    sid = _new_session(client, researcher)
    with transaction(factory) as db:
        jobs.enqueue(db, "probe", sid, _probe_key("dead"), {})
        jobs.enqueue(db, "probe", sid, _probe_key("live"), {})
    lease = 0.6
    with transaction(factory) as db:
        dead = jobs.claim(db, "probe", "dead-worker", lease)
        assert dead is not None
        dead_id = dead.id
    with transaction(factory) as db:
        live = jobs.claim(db, "probe", "live-worker", lease)
        assert live is not None
        live_id = live.id
    beat = runner._Heartbeat(factory, live_id, "live-worker", lease)
    beat.start()
    try:
        time.sleep(lease * 2.5)
        with transaction(factory) as db:  # the dead one's lease ran out; the live one's did not
            again = jobs.claim(db, "probe", "rescuer", lease)
            assert again is not None and again.id == dead_id and again.attempts == 2
            assert jobs.claim(db, "probe", "rescuer", lease) is None
    finally:
        beat.stop()
    with factory() as db:
        job = db.get(Job, live_id)
        assert job is not None and job.claimed_by == "live-worker"
        assert job.claimed_at is not None
        stamp = job.claimed_at.replace(tzinfo=None)
        assert utcnow().replace(tzinfo=None) - stamp < timedelta(seconds=lease)


def test_abandoned_transactions_never_block_the_next_writer(
    factory: sessionmaker[Session],
) -> None:
    """SQLite writers of one process queue on a lock (server/db.py): a session closed
    mid-transaction, an invalidated connection or an exception must all give it back."""
    from sqlalchemy import text

    db = factory()
    db.execute(text("SELECT 1 FROM jobs"))
    db.close()
    c = factory()
    c.execute(text("SELECT 1 FROM jobs"))
    c.connection().invalidate()
    c.close()
    with pytest.raises(ValueError), transaction(factory) as t:
        t.execute(text("SELECT 1 FROM jobs"))
        raise ValueError
    t0 = time.monotonic()
    with transaction(factory) as t:
        t.execute(text("SELECT 1 FROM jobs"))
    assert time.monotonic() - t0 < 1.0
