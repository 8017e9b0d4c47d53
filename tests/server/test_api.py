"""The API through a TestClient, with the workers pumped inline."""

from __future__ import annotations

import itertools
import json
import uuid

from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Answer, Job, ModelVersion
from tests.support.server import (
    Workers,
    feedback_study,
    join,
    next_query,
    post_answer,
    preference_study,
)


def _counts(factory: sessionmaker[Session]) -> tuple[int, int, int]:
    with factory() as db:
        return (
            db.scalar(select(func.count()).select_from(Answer)) or 0,
            db.scalar(select(func.count()).select_from(Job)) or 0,
            db.scalar(select(func.count()).select_from(ModelVersion)) or 0,
        )


def test_study_validation_and_auth(client: TestClient, researcher: dict[str, str]) -> None:
    assert client.post("/api/v1/studies", json=feedback_study()).status_code == 401
    bad = feedback_study(task="push", grid_rows=20, n_way=30)
    r = client.post("/api/v1/studies", json=bad, headers=researcher)
    assert r.status_code == 422
    reasons = " ".join(r.json()["detail"])
    assert "needs task 'wipe'" in reasons and "n_way=30" in reasons and "grid 20x2" in reasons
    assert client.get("/api/v1/studies/nope", headers=researcher).status_code == 404
    assert client.post("/api/v1/studies/nope/join", json={}).status_code == 404
    r = client.post(
        "/api/v1/studies",
        content=b"{not json",
        headers={**researcher, "Content-Type": "application/json"},
    )
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "json_invalid"
    assert client.get("/api/v1/studies", headers=researcher).json()["count"] == 0


def test_feedback_session_bad_input_and_export(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    # An MP4 study: the public, content-addressed video route (state clips: test_state_clips).
    body = feedback_study(clips="video")
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    me, other = join(client, study["id"]), join(client, study["id"])
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 202 and r.headers["Retry-After"]
    q = next_query(client, me, workers)
    assert q["kind"] == "feedback" and len(q["clips"]) == 1 and q["model_version"] == 0
    assert q["feedback"]["rows"] == 2
    # The clip: Range, ETag, immutable caching.
    url = q["clips"][0]["url"]
    full = client.get(url)
    assert full.status_code == 200 and full.headers["content-type"] == "video/mp4"
    assert "immutable" in full.headers["cache-control"]
    part = client.get(url, headers={"Range": "bytes=0-99"})
    assert part.status_code == 206 and len(part.content) == 100
    assert client.get(url, headers={"If-None-Match": full.headers["etag"]}).status_code == 304
    assert client.get("/api/v1/clips/..%2f..%2fetc.mp4").status_code == 404

    before = _counts(factory)
    aid = uuid.uuid4().hex
    bad_bodies = [
        ({"answer_id": aid, "query_id": q["id"], "feedback": 2}, 422),
        ({"answer_id": aid, "query_id": q["id"], "feedback": 1.0}, 422),
        ({"answer_id": aid, "query_id": q["id"], "feedback": True}, 422),
        (
            {
                "answer_id": aid,
                "query_id": q["id"],
                "preference": {"kind": "choice", "clip_id": "x"},
            },
            422,
        ),
        ({"answer_id": aid, "query_id": "missing", "feedback": 1}, 404),
    ]
    for body, code in bad_bodies:
        r = client.post("/api/v1/session/answers", json=body, headers=me)
        assert r.status_code == code, (body, r.text)
        assert r.json()["detail"]
    r = client.post(
        "/api/v1/session/answers",
        content=b'{"answer_id": ',
        headers={**me, "Content-Type": "application/json"},
    )
    assert r.status_code == 422
    r = client.post(
        "/api/v1/session/answers",
        json={"answer_id": aid, "query_id": q["id"], "feedback": 1},
        headers=other,
    )
    assert r.status_code == 403 and "another session" in r.json()["detail"]
    assert _counts(factory) == before  # nothing written by any refused answer

    good = {"answer_id": aid, "query_id": q["id"], "feedback": 1}
    r = client.post("/api/v1/session/answers", json=good, headers=me)
    assert r.status_code == 201 and r.json()["replayed"] is False
    after = _counts(factory)
    r = client.post("/api/v1/session/answers", json=good, headers=me)  # retry: same result
    assert r.status_code == 200 and r.json()["replayed"] is True
    r = client.post(
        "/api/v1/session/answers",
        headers=me,
        json={**good, "answer_id": uuid.uuid4().hex, "feedback": -1},
    )
    assert r.status_code == 409
    assert _counts(factory) == after

    for _ in range(2):
        q = next_query(client, me, workers)
        r = post_answer(client, me, q["id"], feedback=1)
        assert r.status_code == 201
    workers.drain()
    r = client.get("/api/v1/session/next", headers=me)
    assert r.json()["status"] == "complete" and r.json()["progress"]["completion_code"]

    rows = [
        json.loads(line)
        for line in client.get(
            f"/api/v1/studies/{study['id']}/export", headers=researcher
        ).text.splitlines()
    ]
    assert len(rows) == 3 and len({r["answer_id"] for r in rows}) == 3
    # Closing the loop: each query was planned with the version its previous answer made.
    for prev, nxt in itertools.pairwise(rows):
        assert nxt["planned_with_version"] == prev["model_version_after_id"]
    assert [r["model_version_after"] for r in rows] == [1, 2, 3]
    csv = client.get(f"/api/v1/studies/{study['id']}/export?format=csv", headers=researcher)
    assert csv.status_code == 200 and len(csv.text.strip().splitlines()) == 4
    sessions = client.get(f"/api/v1/studies/{study['id']}/sessions", headers=researcher).json()
    assert sessions["count"] == 2


def test_preference_session(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
) -> None:
    study = client.post("/api/v1/studies", json=preference_study(), headers=researcher).json()
    me = join(client, study["id"])
    q = next_query(client, me, workers)
    assert q["kind"] == "preference" and len(q["clips"]) == 2
    sid = client.get("/api/v1/session", headers=me).json()["session_id"]
    truth = client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher)
    assert truth.status_code == 200 and truth.json()["true_phi"] == 0.84
    assert (
        client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=me).status_code == 401
    )
    r = post_answer(client, me, q["id"], preference={"kind": "choice", "clip_id": "not-in-query"})
    assert r.status_code == 422 and "is not in query" in r.json()["detail"]
    choice = {"kind": "choice", "clip_id": q["clips"][1]["id"]}
    r = post_answer(client, me, q["id"], preference=choice)
    assert r.status_code == 201 and r.json()["choice"] == 1
    q2 = next_query(client, me, workers)
    assert q2["model_version"] == 1
    r = post_answer(client, me, q2["id"], preference={"kind": "tie"})
    assert r.status_code == 201
    workers.drain()
    info = client.get(f"/api/v1/sessions/{sid}", headers=researcher).json()
    assert len(info["metrics"]["si"]) == 3 and info["status"] == "complete"


def test_openapi_types_every_response(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path, ops in spec["paths"].items():
        for op in ops.values():
            ok = op["responses"].get("200") or op["responses"].get("201")
            assert ok and ok.get("content"), path
