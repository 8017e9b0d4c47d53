"""A study's pool: sessions made ahead of joins, first queries ready, work ranked last."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from core.sysid.slices import PROBE_ROLLOUTS
from server.models import StudySession
from server.services import jobs
from server.services.blobs import npy_bytes
from server.settings import Settings
from server.statuses import JobKind
from server.workers.runner import Worker
from tests.support.server import Workers, feedback_study, preference_study


def _pool(client: TestClient, researcher: dict[str, str], study_id: str) -> dict[str, int]:
    """The pool's size, sessions waiting and sessions ready."""
    r = client.get(f"/api/v1/studies/{study_id}/pool", headers=researcher)
    assert r.status_code == 200, r.text
    return {k: int(r.json()[k]) for k in ("size", "pooled", "ready")}


def test_a_join_claims_a_prepared_session_and_the_pool_is_topped_up(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    body = preference_study(budget=2, seed=3, speed={"pool_size": 2})
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    assert _pool(client, researcher, study["id"]) == {"size": 2, "pooled": 2, "ready": 0}
    workers.drain()
    assert _pool(client, researcher, study["id"]) == {"size": 2, "pooled": 2, "ready": 2}
    # Nobody's yet: not listed, not counted.
    sessions = client.get(f"/api/v1/studies/{study['id']}/sessions", headers=researcher)
    assert sessions.json()["count"] == 0
    with factory() as db:
        oldest = db.scalars(
            select(StudySession.id, StudySession.seed)
            .where(StudySession.study_id == study["id"])
            .order_by(StudySession.created_at)
        ).all()

    r = client.post(f"/api/v1/studies/{study['id']}/join", json={"external_id": "p1"})
    assert r.status_code == 201, r.text
    joined = r.json()
    assert joined["session_id"] == oldest[0]  # the oldest: a seeded study keeps its order
    me = {"Authorization": f"Bearer {joined['token']}"}
    # The first query is there at once: no worker ran since the join.
    nxt = client.get("/api/v1/session/next", headers=me)
    assert nxt.status_code == 200 and nxt.json()["status"] == "ready", nxt.text
    assert _pool(client, researcher, study["id"]) == {"size": 2, "pooled": 2, "ready": 1}
    with factory() as db:  # the refill is prepared later, after the burst of joins
        assert jobs.peek(db, JobKind.SYSID, 60.0) is None
        db.rollback()
    listed = client.get(f"/api/v1/studies/{study['id']}/sessions", headers=researcher).json()
    assert [s["id"] for s in listed["data"]] == [joined["session_id"]]
    got = client.get(f"/api/v1/studies/{study['id']}", headers=researcher).json()
    assert got["n_sessions"] == 1
    # The refill waits unless someone joins first: then it is theirs, and prepared at once.
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={})
    client.post(f"/api/v1/studies/{study['id']}/join", json={})
    with factory() as db:
        job = jobs.peek(db, JobKind.SYSID, 60.0)
        assert job is not None and job.session_id != r.json()["session_id"]  # ready already
        db.rollback()


def test_pool_work_ranks_behind_participants(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
) -> None:
    pooled = feedback_study(name="pooled", speed={"pool_size": 3})
    client.post("/api/v1/studies", json=pooled, headers=researcher)
    # A participant who joins later than the pool was made still comes first.
    waiting = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()
    sid = client.post(f"/api/v1/studies/{waiting['id']}/join", json={}).json()["session_id"]
    order = []
    with factory() as db:
        while (job := jobs.claim(db, JobKind.COACH, "w", 60.0)) is not None:
            order.append(job.session_id)
            jobs.finish(job)
        db.commit()
    assert order[0] == sid and len(order) == 4
    with factory() as db:
        is_pooled = dict(db.execute(select(StudySession.id, StudySession.pooled)).tuples().all())
    assert [is_pooled[s] for s in order] == [False, True, True, True]


def test_a_first_versions_probe_rollout_runs_before_its_transaction(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    settings: Settings,
) -> None:
    body = preference_study(seed=4, speed={"pool_size": 1})
    client.post("/api/v1/studies", json=body, headers=researcher)
    w = Worker("sysid", settings, factory)
    w._setup()
    role: Any = w.role
    role._prepare_probe()  # the next job is the pooled session's first version
    assert len(role._probes) == PROBE_ROLLOUTS  # its episodes, one per probe seed
    made = np.concatenate(list(role._probes.values()))
    assert w.run_once() and role._probes == {}  # taken by the update, not rolled out again
    with factory() as db:
        (s,) = db.scalars(select(StudySession)).all()
        assert s.probe_slices == npy_bytes(made)
