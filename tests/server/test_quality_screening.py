"""Practice, catch and repeat queries through the API and real workers, on SQLite and
PostgreSQL: two failed catches screen the session out live, and its later answers are
stored but create no model version."""

from __future__ import annotations

import hashlib

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Answer, ModelVersion, Query, StudySession
from server.schemas import QualityConfig, StudyConfig
from server.services.known_answers import known_choice, query_role
from server.statuses import QueryKind, QueryRole
from tests.support.server import Workers, next_when_ready, post_answer, preference_study

QUALITY = {
    "practice_preference": 1,
    "catch_rate": 0.4,
    "repeat_rate": 0.3,
    "max_failed_catches": 2,
}
WANTED = [QueryRole.PRACTICE, QueryRole.LEARN, QueryRole.REPEAT, QueryRole.CATCH, QueryRole.CATCH]


def _study_seed() -> int:
    """A study seed whose first session's preference stream opens as WANTED (roles are
    drawn from the session's seed, which a seeded study derives from (seed, 0))."""
    cfg = StudyConfig(task="wipe", mode="preference", quality=QualityConfig.model_validate(QUALITY))
    for seed in range(5000):
        s = int(np.random.default_rng([seed, 0]).integers(2**31 - 1))
        roles = [query_role(cfg, s, QueryKind.PREFERENCE, i, can_repeat=i >= 2) for i in range(5)]
        if roles == WANTED:
            return seed
    raise AssertionError("no seed opens the stream as wanted")


def _versions(factory: sessionmaker[Session], session_id: str) -> int:
    with factory() as db:
        return db.scalar(select(func.count()).where(ModelVersion.session_id == session_id)) or 0


def _role(factory: sessionmaker[Session], query_id: str) -> str:
    with factory() as db:
        q = db.get(Query, query_id)
        assert q is not None
        return q.role


def test_failed_catches_screen_out_and_later_answers_do_not_learn(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    body = preference_study(budget=8, seed=_study_seed(), quality=QUALITY)
    study = client.post("/api/v1/studies", headers=researcher, json=body).json()
    joined = client.post(f"/api/v1/studies/{study['id']}/join", json={}).json()
    me = {"Authorization": f"Bearer {joined['token']}"}
    sid = joined["session_id"]
    values = study["candidates"]
    shas: dict[str, list[str]] = {}
    roles = []
    for i in range(5):
        nxt = next_when_ready(client, me, workers)
        assert nxt["status"] == "ready"
        q = nxt["query"]
        role = _role(factory, q["id"])
        roles.append(role)
        # Only practice says so: a catch or a repeat looks like any other query.
        assert q["role"] == ("practice" if role == QueryRole.PRACTICE else "learn")
        truth = client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher)
        cands = [c["candidate_index"] for c in truth.json()["clips"]]
        known = known_choice(values, cands, 0.84)
        assert known is not None or role in (QueryRole.LEARN, QueryRole.REPEAT)
        right = known or 0
        if role == QueryRole.PRACTICE:
            assert q["practice"]["expected_clip_id"] == q["clips"][right]["id"]
            assert q["practice"]["explanation"]
        if role == QueryRole.CATCH:  # far apart: the truth's neighbour against the far end
            assert sorted(cands) == [0, 8]
        # The clips' content: a repeat shows the very same state clips (same bytes).
        clip_shas = sorted(
            hashlib.sha256(client.get(c["state_url"], headers=me).content).hexdigest()
            for c in q["clips"]
        )
        if role == QueryRole.REPEAT:
            assert clip_shas in shas.values()  # an earlier query's clips, the same files
        shas[q["id"]] = clip_shas
        pick = right if role != QueryRole.CATCH else 1 - right  # fail every catch
        before = _versions(factory, sid)
        r = post_answer(
            client, me, q["id"], preference={"kind": "choice", "clip_id": q["clips"][pick]["id"]}
        )
        assert r.status_code == 201, r.text
        # Practice is not counted toward the budget.
        assert r.json()["progress"]["answered"] == max(0, i)
        workers.drain()
        learnt = _versions(factory, sid) - before
        assert learnt == (1 if role == QueryRole.LEARN else 0), role
    assert roles == WANTED
    # The second failed catch screened the session out, in the answer's own transaction.
    nxt = client.get("/api/v1/session/next", headers=me).json()
    assert nxt["status"] == "complete"
    assert nxt["progress"]["status"] == "screened_out"
    versions = _versions(factory, sid)
    # A later answer (to the query proposed meanwhile, as a client that fetched it in the
    # same moment would send it) is stored but feeds no model.
    with factory() as db, db.begin():
        later = db.scalar(
            select(Query)
            .where(Query.session_id == sid, Query.status == "ready")
            .order_by(Query.seq)
        )
        assert later is not None
        later.served_at = func.now()
        later_id, later_role = later.id, later.role
        clip_id = later.clips[0].id
    r = post_answer(client, me, later_id, preference={"kind": "choice", "clip_id": clip_id})
    assert r.status_code == 201, r.text
    workers.drain()
    assert _versions(factory, sid) == versions
    with factory() as db:
        a = db.scalar(select(Answer).where(Answer.query_id == later_id))
        assert a is not None and a.applied_at is not None  # processed, not learnt from
        s = db.get(StudySession, sid)
        assert s is not None and s.status == "screened_out"
    quality = client.get(f"/api/v1/studies/{study['id']}/quality", headers=researcher).json()
    (row,) = quality["sessions"]
    assert row["catches"] == 2 and row["catches_passed"] == 0
    assert row["exclusion"].startswith("2 failed catch")
    assert row["practice_answered"] == 1 and row["answered"] == 5
    # The first repeat was answered as its original (the later answer may repeat too).
    assert row["repeats"] == 1 + (later_role == QueryRole.REPEAT)
    assert row["repeat_agreement"] >= 0.5
    assert row["eps"]["answers"] == 5  # learn, repeat, two catches, the later answer
    assert 0 < row["eps"]["low"] < row["eps"]["mean"] < row["eps"]["high"] < 1
