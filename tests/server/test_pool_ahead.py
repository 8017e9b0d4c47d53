"""Queries prepared ahead of the answer: preferences planned one answer ahead (ready at
the answer, replanned when not), and the feedback branch a judging participant needs
rendered first."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from core.humans.outcomes import StepOutcome
from core.humans.registry import make_feedback_teacher
from server.models import ModelVersion, Query
from server.services.preference_ahead import AHEAD_BRANCH
from server.settings import Settings
from server.workers.runner import Worker
from tests.support.server import Workers, feedback_study, preference_study, ready_query


def _tie(client: TestClient, me: dict[str, str], q: dict[str, Any]) -> None:
    body = {"answer_id": uuid.uuid4().hex, "query_id": q["id"], "preference": {"kind": "tie"}}
    assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201


def _queries(factory: sessionmaker[Session], sid: str) -> list[tuple[int, int, str, int]]:
    """(seq, branch, status, number of the SI version that planned it), in seq order."""
    with factory() as db:
        rows = db.execute(
            select(Query.seq, Query.branch, Query.status, ModelVersion.number)
            .join(ModelVersion, ModelVersion.id == Query.model_version_id)
            .where(Query.session_id == sid)
            .order_by(Query.seq, Query.branch)
        ).all()
    return [(int(s), int(b), str(st), int(n)) for s, b, st, n in rows]


def test_the_next_preference_is_ready_before_the_answer_and_replanned_when_it_is_not(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
    settings: Settings,
) -> None:
    body = preference_study(budget=4, seed=2, speed={"preference_ahead": True})
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={}).json()
    me, sid = {"Authorization": f"Bearer {r['token']}"}, r["session_id"]
    workers.drain()
    # Query 1 was planned with query 0, by the same version, and rendered already.
    assert _queries(factory, sid) == [(0, -1, "ready", 0), (1, AHEAD_BRANCH, "ready", 0)]
    q0 = ready_query(client, me)
    _tie(client, me, q0)
    # No worker has run since the answer: the next query is there at once.
    q1 = ready_query(client, me)
    assert q1["seq"] == 1 and q1["model_version"] == 0
    sysid = Worker("sysid", settings, factory)
    sysid._setup()
    assert sysid.run_once()  # answer 0: query 1 is kept (ready), query 2 planned by v1
    assert _queries(factory, sid)[1:] == [
        (1, AHEAD_BRANCH, "ready", 0),
        (2, AHEAD_BRANCH, "rendering", 1),
    ]
    _tie(client, me, q1)
    assert sysid.run_once()  # answer 1: query 2 was not ready, so it is planned again
    assert _queries(factory, sid)[2:] == [
        (2, AHEAD_BRANCH, "discarded", 1),
        (2, -1, "rendering", 2),
        (3, AHEAD_BRANCH, "rendering", 2),
    ]
    workers.drain()
    q2 = ready_query(client, me)
    assert q2["seq"] == 2 and q2["model_version"] == 2  # with the last answer


def test_an_ahead_query_answered_before_the_last_update_stays_the_one_shown(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    body = preference_study(budget=4, seed=5, speed={"preference_ahead": True})
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={}).json()
    me, sid = {"Authorization": f"Bearer {r['token']}"}, r["session_id"]
    workers.drain()
    _tie(client, me, ready_query(client, me))
    _tie(client, me, ready_query(client, me))  # query 1 answered before answer 0's update ran
    workers.drain()
    live = [(seq, b, st) for seq, b, st, _ in _queries(factory, sid) if st != "discarded"]
    # One query per position: query 1 is the one answered, never planned a second time.
    assert [seq for seq, _, _ in live] == [0, 1, 2, 3]
    assert live[1] == (1, AHEAD_BRANCH, "answered")
    assert ready_query(client, me)["seq"] == 2


def test_the_feedback_branch_rendered_first_is_the_one_a_judging_participant_needs(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    # All four moves (not the on-desk default): on a 2 x 2 desk two moves remain and
    # the answer rarely changes which one comes next, leaving too few steps with a
    # choice of branch for this test to mean anything.
    body = feedback_study(
        budget=8, episode_steps=8, seed=11, coach_alpha=20.0, coach_variant="logit_features_bounded"
    )
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    teacher = make_feedback_teacher("perfect")
    rng = np.random.default_rng(0)
    ahead = 0
    for _ in range(2):
        r = client.post(f"/api/v1/studies/{study['id']}/join", json={}).json()
        me, sid = {"Authorization": f"Bearer {r['token']}"}, r["session_id"]
        workers.drain()
        q = ready_query(client, me)
        for seq in range(1, 8):
            truth = client.get(
                f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher
            )
            f = teacher.feedback(StepOutcome(**truth.json()["step"]), rng)
            with factory() as db:
                rendered = db.scalars(
                    select(Query.branch)
                    .where(Query.session_id == sid, Query.seq == seq)
                    .order_by(Query.created_at, Query.id)
                ).all()
            body = {"answer_id": uuid.uuid4().hex, "query_id": q["id"], "feedback": f}
            assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201
            workers.drain()
            q = ready_query(client, me)
            with factory() as db:
                chosen = db.get(Query, q["id"])
                assert chosen is not None and chosen.branch == rendered[0], (seq, rendered)
            ahead += len(rendered) > 1
    assert ahead >= 3  # steps where more than one branch was possible
