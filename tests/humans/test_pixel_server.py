"""The pixel teacher through a real `coachlab serve`: it answers from what a browser gets.

A plain HTTP client with no researcher token fetches each clip by its URL; the answer it
gives is compared with the truth endpoint (asked separately, by the test), and whole
sessions run through `coachlab simulate`'s code with `--teacher pixel`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from core.humans.outcomes import StepOutcome
from core.humans.pixel import PixelTeacher
from server.simulate import pixel_answer, simulate
from tests.support.harness import Served, serve_subprocess

FEEDBACK = {
    "name": "pixel feedback",
    "task": "wipe",
    "mode": "feedback",
    "grid_rows": 2,
    "grid_cols": 2,
    "episode_steps": 3,
    "budget": 6,
    "seed": 1,
}
PREFERENCE = {
    "name": "pixel preference",
    "task": "wipe",
    "mode": "preference",
    "budget": 3,
    "true_phi": {"kind": "fixed", "value": 0.78},
    "seed": 1,
}


@pytest.fixture(scope="module")
def srv() -> Iterator[Served]:
    with serve_subprocess() as served:
        yield served


def next_query(c: httpx.Client, me: dict[str, str]) -> dict[str, Any]:
    for _ in range(20):
        nxt = c.get("/api/v1/session/next", headers=me, params={"wait_s": 5}).json()
        if nxt["status"] == "ready":
            query: dict[str, Any] = nxt["query"]
            return query
    raise AssertionError("no query became ready")


def test_pixel_answers_use_clip_urls_only_and_match_the_truth(srv: Served) -> None:
    study = srv.create_study(FEEDBACK)
    asked: list[str] = []
    with httpx.Client(
        base_url=srv.url,
        timeout=30.0,
        event_hooks={"request": [lambda r: asked.append(r.url.path)]},
    ) as browser:
        joined = browser.post(f"/api/v1/studies/{study}/join", json={}).json()
        me = {"Authorization": f"Bearer {joined['token']}"}
        judge = PixelTeacher(joined["task"], "pixel")
        rng = np.random.default_rng(0)
        with srv.client() as research:
            for _ in range(3):
                q = next_query(browser, me)
                asked.clear()
                body: dict[str, Any] = {"answer_id": f"pixel-{q['id']}", "query_id": q["id"]}
                step = pixel_answer(browser, q, judge, rng, body, me)
                # What it fetched: the clips' videos, by the URLs the query named, and
                # nothing else (state clips: their MP4s, made by the server from the
                # poses the page would have drawn).
                assert asked == [c["url"] for c in q["clips"]]
                assert all(p.startswith("/api/v1/session/clips/") for p in asked)
                assert all(p.endswith(".mp4") for p in asked)
                truth = research.get(
                    f"/api/v1/sessions/{joined['session_id']}/queries/{q['id']}/truth"
                ).json()
                assert step == StepOutcome(**truth["step"])
                r = browser.post("/api/v1/session/answers", headers=me, json=body)
                assert r.status_code == 201, r.text


def test_pixel_sessions_run_through_simulate(srv: Served) -> None:
    fb, pref = srv.create_study(FEEDBACK), srv.create_study(PREFERENCE)
    (fb_run,) = simulate(srv.url, fb, "pixel", srv.token)
    (pref_run,) = simulate(srv.url, pref, "pixel:0.0", srv.token)
    assert fb_run.error is None and fb_run.answers == FEEDBACK["budget"]
    assert fb_run.completion_code and len(fb_run.coverage_by_episode) == 2
    assert sum(fb_run.verdicts_by_episode) >= 3  # slides (+1) and bumps (-1) were judged
    assert pref_run.error is None and pref_run.answers == PREFERENCE["budget"]
    assert len(pref_run.si_error) == PREFERENCE["budget"] + 1
