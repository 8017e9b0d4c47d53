"""Practice and catch feedback steps through the API and real workers, on SQLite and
PostgreSQL: each makes a move whose verdict the grid decides, the practice step carries
that verdict for the page, and neither answer updates π_abstract."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.models import ModelVersion, Query
from server.schemas import QualityConfig, StudyConfig
from server.services.known_answers import query_role
from server.statuses import QueryKind, QueryRole
from tests.support.server import Workers, feedback_study, next_when_ready, post_answer

QUALITY = {"practice_feedback": 1, "catch_rate": 0.5}
WANTED = [QueryRole.PRACTICE, QueryRole.CATCH, QueryRole.LEARN]


def _study_seed() -> int:
    """A study seed whose first session's steps come as WANTED (see test_quality_screening)."""
    cfg = StudyConfig(task="wipe", quality=QualityConfig.model_validate(QUALITY))
    for seed in range(5000):
        s = int(np.random.default_rng([seed, 0]).integers(2**31 - 1))
        if [query_role(cfg, s, QueryKind.FEEDBACK, i) for i in range(3)] == WANTED:
            return seed
    raise AssertionError("no seed opens the stream as wanted")


def test_practice_and_catch_steps_have_obvious_verdicts_and_teach_nothing(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    body = feedback_study(budget=2, seed=_study_seed(), quality=QUALITY)
    study = client.post("/api/v1/studies", headers=researcher, json=body).json()
    joined = client.post(f"/api/v1/studies/{study['id']}/join", json={}).json()
    me = {"Authorization": f"Bearer {joined['token']}"}
    sid = joined["session_id"]
    for i, role in enumerate(WANTED):
        nxt = next_when_ready(client, me, workers)
        assert nxt["status"] == "ready", nxt
        q = nxt["query"]
        with factory() as db:
            row = db.get(Query, q["id"])
            assert row is not None and row.role == role
            before = db.scalar(select(func.count()).where(ModelVersion.session_id == sid)) or 0
        step = client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher)
        truth = step.json()["step"]
        verdict = -1 if truth["wall_bump"] else 1 if truth["entered_unwiped"] else 0
        if role != QueryRole.LEARN:
            assert verdict != 0, truth  # a wall bump or a fresh cell: obvious to anyone
        if role == QueryRole.PRACTICE:
            assert q["role"] == "practice"
            assert q["practice"]["expected_feedback"] == verdict
            assert q["practice"]["explanation"]
        else:
            assert q["role"] == "learn" and q["practice"] is None
        r = post_answer(client, me, q["id"], feedback=verdict)
        assert r.status_code == 201, r.text
        assert r.json()["progress"]["answered"] == i  # the practice step is not counted
        workers.drain()
        with factory() as db:
            after = db.scalar(select(func.count()).where(ModelVersion.session_id == sid)) or 0
        assert after - before == (1 if role == QueryRole.LEARN else 0)
    nxt = client.get("/api/v1/session/next", headers=me).json()
    assert nxt["status"] == "complete" and nxt["progress"]["status"] == "complete"
    quality = client.get(f"/api/v1/studies/{study['id']}/quality", headers=researcher).json()
    (s,) = quality["sessions"]
    assert (s["catches"], s["catches_passed"], s["practice_answered"]) == (1, 1, 1)
