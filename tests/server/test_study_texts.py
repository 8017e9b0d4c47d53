"""A study's texts: set through the API (validated), defaulted from the task table, and
handed to the participant with the join and with every query."""

from __future__ import annotations

import dataclasses
from typing import Any

from fastapi.testclient import TestClient

from core.tasks import TASKS, task_spec
from server.schemas import StudyTexts
from tests.support.server import Workers, feedback_study, preference_study


def _join(client: TestClient, study_id: str) -> tuple[dict[str, Any], dict[str, str]]:
    r = client.post(f"/api/v1/studies/{study_id}/join", json={})
    assert r.status_code == 201, r.text
    body: dict[str, Any] = r.json()
    return body, {"Authorization": f"Bearer {body['token']}"}


def _first_query(client: TestClient, me: dict[str, str], workers: Workers) -> dict[str, Any]:
    workers.drain()
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200, r.text
    q: dict[str, Any] = r.json()["query"]
    return q


def test_a_custom_question_reaches_the_join_and_every_query(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    texts = {"feedback_question": "  Does the sponge go somewhere new?  ", "good_example": "Nice."}
    r = client.post(
        "/api/v1/studies", json=feedback_study(texts=texts, tutorial=True), headers=researcher
    )
    assert r.status_code == 201, r.text
    assert r.json()["config"]["texts"]["feedback_question"] == "Does the sponge go somewhere new?"
    joined, me = _join(client, r.json()["id"])
    wipe = task_spec("wipe").texts
    assert joined["texts"] == {
        "feedback_question": "Does the sponge go somewhere new?",
        "preference_question": wipe.preference_question,
        "instructions": wipe.instructions,
        "good_example": "Nice.",
        "bad_example": wipe.bad_example,
        "tutorial": True,
    }
    assert _first_query(client, me, workers)["question"] == "Does the sponge go somewhere new?"


def test_without_texts_a_query_asks_its_task_question(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    r = client.post(
        "/api/v1/studies",
        json=preference_study(task="push", true_phi={"kind": "fixed", "value": 0.5}),
        headers=researcher,
    )
    assert r.status_code == 201, r.text
    joined, me = _join(client, r.json()["id"])
    push = task_spec("push").texts
    assert joined["texts"]["tutorial"] is False
    assert joined["texts"]["preference_question"] == push.preference_question
    q = _first_query(client, me, workers)
    assert q["kind"] == "preference" and q["question"] == push.preference_question
    assert push.preference_question != task_spec("wipe").texts.preference_question


def test_bad_texts_are_refused_with_the_field_named(
    client: TestClient, researcher: dict[str, str]
) -> None:
    cases = [
        ({"preference_question": "x" * 161}, "at most 160 characters"),
        ({"instructions": "   "}, "texts.instructions must not be empty"),
        ({"feedback_question": "Good?\nBad?"}, "texts.feedback_question must not contain control"),
        ({"bad_example": "y" * 301}, "at most 300 characters"),
        ({"questions": "which?"}, "Extra inputs are not permitted"),
    ]
    for texts, reason in cases:
        r = client.post("/api/v1/studies", json=feedback_study(texts=texts), headers=researcher)
        assert r.status_code == 422, (texts, r.text)
        assert reason in r.text, (texts, r.text)
    assert client.get("/api/v1/studies", headers=researcher).json()["count"] == 0


def test_every_tasks_default_texts_are_valid_study_texts() -> None:
    # A researcher who starts from the defaults can store them as the study's own.
    for task in TASKS:
        defaults = dataclasses.asdict(task_spec(task).texts)
        assert StudyTexts.model_validate(defaults).model_dump() == defaults
