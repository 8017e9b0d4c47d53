"""Render-ahead: only the branches an answer can select, needed work first, long-poll."""

from __future__ import annotations

import threading
import time
import uuid
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Clip, Job, Query, StudySession
from server.services.jobs import claim_render
from server.statuses import QueryStatus
from tests.support.server import Workers, feedback_study


def _join(client: TestClient, study_id: str) -> tuple[dict[str, str], str]:
    r = client.post(f"/api/v1/studies/{study_id}/join", json={})
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}, r.json()["session_id"]


def _ready(client: TestClient, me: dict[str, str]) -> dict[str, Any]:
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200, r.text
    q: dict[str, Any] = r.json()["query"]
    return q


def _branches(factory: sessionmaker[Session], sid: str, seq: int) -> dict[int, str]:
    with factory() as db:
        rows = db.execute(
            select(Query.branch, Query.status).where(Query.session_id == sid, Query.seq == seq)
        ).all()
    return {int(b): str(s) for b, s in rows}


def _clips(factory: sessionmaker[Session], sid: str) -> int:
    with factory() as db:
        return int(
            db.scalar(
                select(func.count())
                .select_from(Clip)
                .join(Query, Query.id == Clip.query_id)
                .where(Query.session_id == sid)
            )
            or 0
        )


def _answer(client: TestClient, me: dict[str, str], q: dict[str, Any], f: int) -> None:
    body = {"answer_id": uuid.uuid4().hex, "query_id": q["id"], "feedback": f}
    r = client.post("/api/v1/session/answers", json=body, headers=me)
    assert r.status_code == 201, r.text


def test_feedback_steps_render_ahead_only_branches_an_answer_can_select(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    study = client.post(
        "/api/v1/studies", json=feedback_study(budget=3, seed=5), headers=researcher
    ).json()
    for f in (-1, 0, 1):
        me, sid = _join(client, study["id"])
        workers.drain()
        q = _ready(client, me)
        ahead = _branches(factory, sid, 1)
        # Never the fourth move: at most one branch per feedback value, all speculative.
        assert 1 <= len(ahead) <= 3 and set(ahead.values()) == {QueryStatus.SPECULATIVE}, ahead
        clips = _clips(factory, sid)
        _answer(client, me, q, f)
        workers.drain()
        nxt = _ready(client, me)
        assert nxt["seq"] == 1
        after = _branches(factory, sid, 1)
        chosen = [b for b, s in after.items() if s == QueryStatus.READY]
        # The branch this answer selected was one rendered ahead: promoted, not rendered.
        assert len(chosen) == 1 and chosen[0] in ahead, (f, ahead, after)
        assert set(after) == set(ahead)
        assert _clips(factory, sid) - clips == len(_branches(factory, sid, 2))


def test_interleaved_steps_render_exactly_the_selected_branch(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    body = feedback_study(mode="both", budget=4, n_way=2, clip_ticks=6, seed=3)
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    me, sid = _join(client, study["id"])
    workers.drain()
    q = _ready(client, me)
    assert q["kind"] == "feedback" and q["seq"] == 0
    # A preference comes between two steps: nothing is rendered for step 1 (seq 2) yet.
    assert _branches(factory, sid, 2) == {}
    _answer(client, me, q, 1)
    workers.drain()
    steps = _branches(factory, sid, 2)
    assert list(steps.values()) == [QueryStatus.READY]  # one branch, the one the answer selected
    pref = _ready(client, me)
    assert pref["kind"] == "preference" and pref["seq"] == 1


def test_claim_render_takes_needed_work_before_speculative(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
) -> None:
    study = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()
    _, sid = _join(client, study["id"])
    keys = [
        f"fb:{sid}:1",  # speculative, oldest
        f"fbspec:{sid}:0:1",  # speculative continuation of the query they wait for
        f"fb:{sid}:2:3",  # needed, two queries ahead
        f"fb:{sid}:0:1",  # needed, the query the participant waits for now
    ]
    with factory() as db, db.begin():
        db.get(StudySession, sid)
        for k in keys:
            db.add(Job(kind="render", session_id=sid, dedupe_key=k, payload={"op": "feedback"}))
    order = []
    for _ in keys:
        with factory() as db, db.begin():
            job = claim_render(db, "test", 60.0)
            assert job is not None
            order.append(job.dedupe_key)
    assert order == [keys[3], keys[2], keys[1], keys[0]]
    with factory() as db, db.begin():
        assert claim_render(db, "test", 60.0) is None
    # A session already shown a query goes before one still waiting for its first.
    _, started = _join(client, study["id"])
    with factory() as db, db.begin():
        db.add(
            Query(session_id=started, seq=0, kind="feedback", status=QueryStatus.READY, branch=0)
        )
        db.add(Job(kind="render", session_id=sid, dedupe_key=f"fb:{sid}:0:2", payload={}))
        db.add(Job(kind="render", session_id=started, dedupe_key=f"fb:{started}:1:0", payload={}))
    with factory() as db, db.begin():
        job = claim_render(db, "test", 60.0)
        assert job is not None and job.session_id == started


def test_next_long_polls_until_the_query_is_ready(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
) -> None:
    study = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()
    me, _ = _join(client, study["id"])
    t = time.perf_counter()
    r = client.get("/api/v1/session/next", params={"wait_s": 0.4}, headers=me)
    waited = time.perf_counter() - t
    assert r.status_code == 202 and r.json()["status"] == "rendering" and waited >= 0.35
    assert client.get("/api/v1/session/next", params={"wait_s": 60}, headers=me).status_code == 422

    got: dict[str, Any] = {}

    def ask() -> None:  # the long-poll in a thread; the GL context stays on this one
        t = time.perf_counter()
        got["r"] = client.get("/api/v1/session/next", params={"wait_s": 8}, headers=me)
        got["waited"] = time.perf_counter() - t

    th = threading.Thread(target=ask)
    th.start()
    time.sleep(0.3)
    workers.drain()
    th.join()
    r = got["r"]
    assert r.status_code == 200 and r.json()["status"] == "ready", r.text
    assert 0.3 <= got["waited"] < 6.0  # returned once ready, well before the 8 s deadline
