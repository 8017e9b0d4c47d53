"""The demo studies show their learning: SI starts from the prior (preferences move it
toward the truth), and feedback episodes end inside a session, so the dashboard's
coverage column fills (it shows finished episodes)."""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from core.tasks import candidates_for
from server.bootstrap import DEMO_STUDIES, DEMO_WIPE, ensure_demo_studies, ensure_researcher
from server.models import Study
from server.schemas import StudyConfig
from server.services.streams import stream_budget
from server.services.studies import episode_steps, study_config
from server.settings import Settings
from server.statuses import QueryKind
from tests.support.server import Workers, post_answer, preference_study


def test_every_demo_starts_from_the_prior_with_its_tutorial() -> None:
    assert {d.task for d in DEMO_STUDIES} == {"wipe", "push"}
    for demo in DEMO_STUDIES:
        assert demo.si_start == "prior" and demo.tutorial
        assert demo.quality.practice_feedback + demo.quality.practice_preference in (2, 3)


def test_the_wipe_demo_finishes_two_episodes_inside_its_budget() -> None:
    steps = episode_steps(DEMO_WIPE)
    feedback = stream_budget(DEMO_WIPE.mode, QueryKind.FEEDBACK, DEMO_WIPE.budget)
    assert 2 * steps <= feedback, (steps, feedback)
    # ... and an episode is long enough to wipe every cell (the start cell is wiped).
    assert steps >= DEMO_WIPE.grid_rows * DEMO_WIPE.grid_cols - 1


def test_bootstrap_stores_the_demos_as_configured(
    settings: Settings, factory: sessionmaker[Session]
) -> None:
    with factory() as db:
        made = ensure_demo_studies(db, ensure_researcher(db, settings))
        db.commit()
        assert len(made) == len(DEMO_STUDIES)
        assert ensure_demo_studies(db, ensure_researcher(db, settings)) == []
    with factory() as db:
        stored = {s.task: study_config(s) for s in db.scalars(select(Study).where(Study.is_demo))}
    for demo in DEMO_STUDIES:
        expected = StudyConfig.model_validate(demo.model_dump(exclude={"name"}))
        assert stored[demo.task] == expected


def _join(client: TestClient, study_id: str) -> tuple[dict[str, str], str]:
    r = client.post(f"/api/v1/studies/{study_id}/join", json={})
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}, r.json()["session_id"]


def _closest_clip(client: TestClient, researcher: dict[str, str], sid: str, q: Any) -> str:
    truth = client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher)
    body = truth.json()
    gaps = [abs(c["candidate"] - body["true_phi"]) for c in body["clips"]]
    return str(body["clips"][int(np.argmin(gaps))]["clip_id"])


def test_a_prior_start_reads_the_middle_of_phi_and_preferences_move_it(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    values = candidates_for("wipe").values
    body = preference_study(
        si_start="prior",
        budget=6,
        sampling="belief",
        seed=1,  # the fresh model's weights and the pairs shown: reproducible
        # Off the midpoint between two candidates, so no pair is a tie for the teacher.
        true_phi={"kind": "fixed", "value": 0.847},
    )
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    me, sid = _join(client, study["id"])
    for _ in range(6):
        workers.drain()
        q = client.get("/api/v1/session/next", headers=me).json()["query"]
        choice = {"kind": "choice", "clip_id": _closest_clip(client, researcher, sid, q)}
        assert post_answer(client, me, q["id"], preference=choice).status_code == 201
    workers.drain()
    si = client.get(f"/api/v1/sessions/{sid}", headers=researcher).json()["metrics"]["si"]
    # The uniform belief: the estimate is Φ's mean, 3.7 cm from this truth.
    assert abs(si[0]["estimate"] - float(np.mean(values))) < 1e-6
    # The answers (the candidate nearer the truth) move the estimate toward it; one may
    # move it away (a pair beyond the truth moves mass between those two alone). These
    # tests run without the pretrained checkpoint: the trunk is a fresh one and the steps
    # are small (with it, 20 answers took the error from 27 to 5 mm: bench/si_prior.py).
    errors = [p["error"] for p in si]
    assert len(errors) == 7, errors
    assert sum(b < a for a, b in pairwise(errors)) >= 5, errors
    assert errors[-1] < errors[0] - 0.0005, errors


def _verdict(client: TestClient, researcher: dict[str, str], sid: str, q: Any) -> int:
    """A careful teacher's verdict on a step: a new cell +1, a bump or a revisit -1."""
    truth = client.get(f"/api/v1/sessions/{sid}/queries/{q['id']}/truth", headers=researcher)
    step = truth.json()["step"]
    return 1 if step["entered_unwiped"] else -1


def test_the_wipe_demo_fills_the_coverage_column_within_its_budget(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    # The demo as configured, its preference clips cut short (only rendering time).
    body = {**DEMO_WIPE.model_dump(mode="json"), "clip_ticks": 5}
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    me, sid = _join(client, study["id"])
    sessions = f"/api/v1/studies/{study['id']}/sessions"
    answered_at_first_episode = None
    while answered_at_first_episode is None:
        workers.drain()
        nxt = client.get("/api/v1/session/next", headers=me).json()
        assert nxt["status"] == "ready", nxt
        q = nxt["query"]
        if q["kind"] == "feedback":
            answer: dict[str, Any] = {"feedback": _verdict(client, researcher, sid, q)}
        else:
            answer = {
                "preference": {
                    "kind": "choice",
                    "clip_id": _closest_clip(client, researcher, sid, q),
                }
            }
        assert post_answer(client, me, q["id"], **answer).status_code == 201
        workers.drain()
        [row] = client.get(sessions, headers=researcher).json()["data"]
        if row["metrics"]["coverage_by_episode"]:
            answered_at_first_episode = row["answered"]
    # The first episode ended (its coverage is in the dashboard's column) with most of
    # the session still to go.
    assert answered_at_first_episode <= DEMO_WIPE.budget // 2 + 2, answered_at_first_episode
    assert 0 < row["metrics"]["coverage_by_episode"][0] <= 1
