"""The session replay in a real Chromium: a participant answers three preferences through
the API, and the researcher's dashboard lists each query with the clips the participant
got (they play), the answer, its response time and the SI estimate after it."""

from __future__ import annotations

import io
import time
import uuid
import zipfile
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pyarrow.parquet as pq
import pytest

from tests.browser.conftest import ARTIFACTS, ServerProcess, screenshot
from tests.browser.helpers import assert_clip_draws, log_in
from tests.browser.test_pages import axe_violations, describe

pytestmark = pytest.mark.browser

ANSWERS: list[dict[str, Any]] = [
    {"kind": "choice", "clip": 1},
    {"kind": "tie"},
    {"kind": "choice", "clip": 0},
]


def answer_preferences(server: ServerProcess, study_id: str) -> str:
    """One participant answering ANSWERS, each 3 s after it was shown; returns its session."""
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=60.0) as c:
        token = c.post(f"/studies/{study_id}/join", json={}).json()["token"]
        auth = {"Authorization": f"Bearer {token}"}
        for want in ANSWERS:
            deadline = time.monotonic() + 60
            while (nxt := c.get("/session/next", headers=auth).json())["status"] != "ready":
                assert time.monotonic() < deadline, nxt
            q = nxt["query"]
            pref: dict[str, Any] = {"kind": want["kind"]}
            if "clip" in want:
                pref["clip_id"] = q["clips"][want["clip"]]["id"]
            shown = datetime.now(UTC) - timedelta(seconds=5)
            body = {
                "answer_id": uuid.uuid4().hex,
                "query_id": q["id"],
                "preference": pref,
                "shown_at": shown.isoformat(),
                "answered_at": (shown + timedelta(seconds=3)).isoformat(),
            }
            r = c.post("/session/answers", headers=auth, json=body)
            assert r.status_code == 201, r.text
        session: str = c.get("/session", headers=auth).json()["session_id"]
        return session


def test_replay_lists_each_query_with_its_clips_and_answer(
    server: ServerProcess, page: Any
) -> None:
    study = server.create_study(
        name="Replay study",
        task="wipe",
        mode="preference",
        budget=len(ANSWERS),
        clip_ticks=40,
        true_phi={"kind": "fixed", "value": 0.84},
        sampling="uniform",
        tutorial=False,
    )
    session = answer_preferences(server, study)
    with server.api() as c:
        deadline = time.monotonic() + 60
        while c.get(f"/sessions/{session}").json()["applied"] < len(ANSWERS):
            assert time.monotonic() < deadline, "the SI updates were not applied"
            time.sleep(0.3)
        timeline = c.get(f"/sessions/{session}/timeline").json()

    log_in(page, server)
    page.click("#studies button:has-text('Replay study')")  # the demo studies come first
    page.wait_for_selector("#replay-panel:not([hidden])", timeout=20_000)
    page.wait_for_function(
        "(n) => document.querySelectorAll('#replay > li').length === n",
        arg=len(ANSWERS),
        timeout=20_000,
    )
    items = page.locator("#replay > li")
    for i, (entry, want) in enumerate(zip(timeline["entries"], ANSWERS, strict=True)):
        item = items.nth(i)
        assert item.get_attribute("data-query") == entry["query_id"]
        # The clips are the ones the participant got: state clips, one stage each.
        assert item.locator(".replay-stage").count() == len(entry["clips"])
        formats = item.locator(".replay-stage").evaluate_all(
            "(s) => s.map((x) => x.dataset.format)"
        )
        assert formats == [c["format"] for c in entry["clips"]] == ["state"] * len(entry["clips"])
        assert item.locator("[data-answer]").get_attribute("data-answer") == want["kind"]
        text = item.inner_text()
        assert "3.0 s" in text
        assert f"SI estimate {entry['after']['estimate']:.3f}" in text and "true φ 0.840" in text
        chosen = item.locator(".replay-clip.chosen")
        if "clip" in want:
            assert chosen.count() == 1 and f"chose clip {want['clip'] + 1}" in text
            assert item.locator(".replay-clip").nth(want["clip"]).get_attribute("class") == (
                "replay-clip chosen"
            )
        else:
            assert chosen.count() == 0 and "tie" in text
    # A clip plays when asked, drawn by the participant page's renderer; asking for
    # another stops the first (one WebGL context at a time).
    first = "#replay > li:first-child .replay-stage"
    page.click(f"{first} .replay-play")
    assert_clip_draws(page, first, "canvas")
    second = "#replay > li:nth-child(2) .replay-stage"
    page.click(f"{second} .replay-play")
    assert_clip_draws(page, second, "canvas")
    assert page.locator("#replay canvas").count() == 1
    assert page.js_errors == [] and page.console_errors == []
    serious = axe_violations(page)
    assert not serious, describe(serious)
    screenshot(page, "dashboard-replay")
    # The study row's Parquet button downloads the tables as a ZIP.
    row = page.locator("#studies tr", has_text="Replay study")
    with page.expect_download() as download:
        row.locator("button[data-export=parquet]").click()
    with zipfile.ZipFile(download.value.path()) as z:
        assert "schema.json" in z.namelist()
        answers = pq.read_table(io.BytesIO(z.read("answers.parquet")))
    assert answers.num_rows == len(ANSWERS) and download.value.suggested_filename.endswith(".zip")
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.locator("#replay-panel").screenshot(path=str(ARTIFACTS / "replay-1280x800.png"))
