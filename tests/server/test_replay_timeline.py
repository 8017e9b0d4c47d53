"""The session replay's timeline, on SQLite and PostgreSQL: each query shown, its clips as
the participant got them, the answer with its response time, and the model after it."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from server.services.researchers import add_researcher
from tests.support.server import (
    Workers,
    feedback_study,
    join,
    next_query,
    post_answer,
    preference_study,
)


def _times(seconds: float) -> dict[str, str]:
    shown = datetime.now(UTC) - timedelta(seconds=30)
    answered = shown + timedelta(seconds=seconds)
    return {"shown_at": shown.isoformat(), "answered_at": answered.isoformat()}


def test_preference_timeline_lists_clips_answers_and_estimates(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> None:
    study = client.post("/api/v1/studies", json=preference_study(), headers=researcher).json()
    me = join(client, study["id"])
    seen = []
    q = next_query(client, me, workers)
    seen.append(q)
    choice = {"kind": "choice", "clip_id": q["clips"][1]["id"]}
    assert post_answer(client, me, q["id"], preference=choice, **_times(4.5)).status_code == 201
    q = next_query(client, me, workers)
    seen.append(q)
    assert (
        post_answer(client, me, q["id"], preference={"kind": "tie"}, **_times(2)).status_code == 201
    )
    workers.drain()
    sid = client.get("/api/v1/session", headers=me).json()["session_id"]

    r = client.get(f"/api/v1/sessions/{sid}/timeline", headers=researcher)
    assert r.status_code == 200, r.text
    t = r.json()
    assert t["task"] == "wipe" and t["true_phi"] == 0.84 and len(t["entries"]) == 2
    for entry, shown in zip(t["entries"], seen, strict=True):
        assert entry["query_id"] == shown["id"] and entry["role"] == "learn"
        assert [c["id"] for c in entry["clips"]] == [c["id"] for c in shown["clips"]]
        assert len(entry["candidates"]) == 2
    first, second = t["entries"]
    assert first["answer"]["kind"] == "choice" and first["answer"]["choice"] == 1
    assert abs(first["answer"]["response_s"] - 4.5) < 1e-6
    assert second["answer"]["kind"] == "tie" and abs(second["answer"]["response_s"] - 2) < 1e-6
    assert [e["after"]["model_version"] for e in t["entries"]] == [1, 2]
    si = client.get(f"/api/v1/sessions/{sid}", headers=researcher).json()["metrics"]["si"]
    assert [e["after"]["estimate"] for e in t["entries"]] == [p["estimate"] for p in si[1:]]
    for e in t["entries"]:
        assert abs(e["after"]["abs_error"] - abs(e["after"]["estimate"] - 0.84)) < 1e-12

    # Only the session's owner sees it; anyone else gets the same 404 as for no session.
    with factory() as db:
        _, other = add_researcher(db, "other")
        db.commit()
    r = client.get(f"/api/v1/sessions/{sid}/timeline", headers={"Authorization": f"Bearer {other}"})
    assert r.status_code == 404 and "does not exist" in r.json()["detail"]
    assert client.get("/api/v1/sessions/nope/timeline", headers=researcher).status_code == 404
    assert client.get(f"/api/v1/sessions/{sid}/timeline").status_code == 401


def test_feedback_timeline_shows_the_coverage_after_each_step(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    # A 3 x 3 desk: three steps cannot wipe it all, so the episode is still under way
    # after the last one (on 2 x 2 the on-desk planner can finish it in three steps, and
    # a finished episode has no coverage "under way").
    body = feedback_study(grid_rows=3, grid_cols=3, episode_steps=8)
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    me = join(client, study["id"])
    verdicts = [1, -1, 0]
    for v in verdicts:
        q = next_query(client, me, workers)
        assert post_answer(client, me, q["id"], feedback=v).status_code == 201
    workers.drain()
    sid = client.get("/api/v1/session", headers=me).json()["session_id"]
    t = client.get(f"/api/v1/sessions/{sid}/timeline", headers=researcher).json()
    assert [e["answer"]["feedback"] for e in t["entries"]] == verdicts
    coverage = [e["after"]["coverage"] for e in t["entries"]]
    # Wiped cells stay wiped, and the last step's coverage is the one the session
    # reports for its episode under way.
    assert coverage == sorted(coverage) and all(1 / 9 <= c <= 4 / 9 for c in coverage)
    info = client.get(f"/api/v1/sessions/{sid}", headers=researcher).json()
    assert coverage[-1] == info["metrics"]["current_episode_coverage"]
    assert all(e["after"]["estimate"] is None for e in t["entries"])
    assert all(len(e["clips"]) == 1 and e["candidates"] is None for e in t["entries"])
