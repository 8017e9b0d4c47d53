"""The post-session questionnaire through the API, on SQLite and PostgreSQL: asked after the
last query, before the code; validated with reasons; stored once; a retry replays."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.models import QuestionnaireAnswer
from server.services.exports.parquet import write_parquet
from tests.support.server import Workers, feedback_study, post_answer

ITEMS: list[dict[str, Any]] = [
    {"kind": "likert", "id": "workload", "text": "How demanding was it?", "scale": 7,
     "labels": ["very low", "very high"]},
    {"kind": "likert", "id": "confidence", "text": "How sure were you?", "required": False},
    {"kind": "text", "id": "comments", "text": "Anything else?", "max_length": 20},
]  # fmt: skip


def _session(client: TestClient, researcher: dict[str, str], **over: Any) -> dict[str, str]:
    body = feedback_study(budget=1, questionnaire=ITEMS, **over)
    study = client.post("/api/v1/studies", json=body, headers=researcher)
    assert study.status_code == 201, study.text
    r = client.post(f"/api/v1/studies/{study.json()['id']}/join", json={})
    return {"Authorization": f"Bearer {r.json()['token']}"}


def _finish(client: TestClient, me: dict[str, str], workers: Workers) -> None:
    workers.drain()
    q = client.get("/api/v1/session/next", headers=me).json()["query"]
    assert post_answer(client, me, q["id"], feedback=0).status_code == 201


def _post(client: TestClient, me: dict[str, str], answers: dict[str, Any]) -> Any:
    return client.post("/api/v1/session/questionnaire", headers=me, json={"answers": answers})


def test_the_questionnaire_comes_after_the_last_query_and_before_the_code(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
    tmp_path: Path,
) -> None:
    me = _session(client, researcher)
    got = client.get("/api/v1/session/questionnaire", headers=me).json()
    assert [i["id"] for i in got["items"]] == ["workload", "confidence", "comments"]
    assert got["answered"] is False and got["items"][0]["labels"] == ["very low", "very high"]
    r = _post(client, me, {"workload": 3})
    assert r.status_code == 409 and "after the last query" in r.text
    _finish(client, me, workers)
    progress = client.get("/api/v1/session", headers=me).json()
    assert progress["status"] == "complete" and progress["questionnaire_pending"] is True
    assert progress["completion_code"] is None  # the code waits for the questionnaire

    answers = {"workload": 6, "comments": "clear\nenough"}
    r = _post(client, me, answers)
    assert r.status_code == 201, r.text
    stored = {"workload": 6, "confidence": None, "comments": "clear\nenough"}
    assert r.json()["answers"] == stored and r.json()["replayed"] is False
    assert r.json()["progress"]["completion_code"]  # the session's own code, now
    assert r.json()["progress"]["questionnaire_pending"] is False
    again = _post(client, me, answers)
    assert again.status_code == 200 and again.json()["replayed"] is True
    other = _post(client, me, {"workload": 2})
    assert other.status_code == 409 and "already answered" in other.text
    with factory() as db:
        rows = db.scalars(select(QuestionnaireAnswer).order_by(QuestionnaireAnswer.id)).all()
        got_rows = [(a.item_id, a.kind, a.rating, a.text) for a in rows]
    assert got_rows == [
        ("workload", "likert", 6, None),
        ("confidence", "likert", None, None),
        ("comments", "text", None, "clear\nenough"),
    ]
    got = client.get("/api/v1/session/questionnaire", headers=me).json()
    assert got["answered"] is True and got["answers"] == stored
    # The export's questionnaire table holds the same rows (docs/exports.md).
    study = client.get("/api/v1/session", headers=me).json()["study_id"]
    write_parquet(factory, study, tmp_path / "export")
    exported = pq.read_table(tmp_path / "export" / "questionnaire_answers.parquet").to_pylist()
    assert [(r["item_id"], r["kind"], r["rating"], r["text"]) for r in exported] == got_rows


def test_bad_answers_are_refused_with_every_reason(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = _session(client, researcher)
    _finish(client, me, workers)
    r = _post(client, me, {"workload": 8, "comments": "x" * 21, "mood": 1})
    assert r.status_code == 422
    reasons = " | ".join(r.json()["detail"])
    assert "mood: not an item" in reasons
    assert "workload: a rating must be a whole number from 1 to 7" in reasons
    assert "comments: at most 20 characters" in reasons
    for bad in ({"confidence": 2}, {"workload": " "}):  # the required rating missing
        r = _post(client, me, bad)
        assert r.status_code == 422 and "workload: this item needs an answer" in r.text
    for value in (True, "4", 2.5):
        r = _post(client, me, {"workload": value})
        assert r.status_code == 422, value
    r = _post(client, me, {"workload": 3, "comments": "bell\x07"})
    assert r.status_code == 422 and "control characters" in r.text
    assert client.get("/api/v1/session/questionnaire").status_code == 401
    assert _post(client, me, {"workload": 3}).status_code == 201


def test_a_study_without_one_has_no_questionnaire(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = _session(client, researcher, name="none")
    study = client.post("/api/v1/studies", json=feedback_study(budget=1), headers=researcher)
    r = client.post(f"/api/v1/studies/{study.json()['id']}/join", json={})
    plain = {"Authorization": f"Bearer {r.json()['token']}"}
    _finish(client, plain, workers)
    assert client.get("/api/v1/session", headers=plain).json()["questionnaire_pending"] is False
    r = _post(client, plain, {})
    assert r.status_code == 404 and "no questionnaire" in r.text
    assert client.get("/api/v1/session/questionnaire", headers=me).status_code == 200


def test_questionnaire_items_are_checked_on_create(
    client: TestClient, researcher: dict[str, str]
) -> None:
    cases = [
        ([ITEMS[0], {**ITEMS[1], "id": "workload"}], "unique (workload repeated)"),
        ([{**ITEMS[0], "labels": ["a", "b", "c"]}], "give 0, 2 (the ends) or 7 labels"),
        ([{**ITEMS[0], "id": "Bad Id"}], "pattern"),
        ([{**ITEMS[0], "scale": 1}], "greater than or equal to 2"),
        ([{**ITEMS[2], "kind": "slider"}], "likert"),
        ([{**ITEMS[2], "max_length": 0}], "greater than or equal to 1"),
    ]
    for items, reason in cases:
        r = client.post(
            "/api/v1/studies", json=feedback_study(questionnaire=items), headers=researcher
        )
        assert r.status_code == 422 and reason in r.text, (items, r.text)
