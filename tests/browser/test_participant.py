"""A participant, keyboard only, in a real Chromium against a real `coachlab serve`."""

from __future__ import annotations

import sqlite3
from typing import Any

import pytest

from tests.browser.conftest import ServerProcess, screenshot

pytestmark = pytest.mark.browser
QUERY_TIMEOUT_MS = 90_000


def join_with_keyboard(page: Any, server: ServerProcess, study_id: str) -> None:
    page.goto(f"{server.url}/join/{study_id}")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "consent"
    page.keyboard.press("Space")
    page.keyboard.press("Tab")
    assert page.evaluate("document.activeElement.id") == "start"
    page.keyboard.press("Enter")


def wait_for_query(page: Any, previous: str | None) -> str:
    """Wait until a new query is on screen with its answer buttons enabled."""
    page.wait_for_function(
        """(prev) => {
            const s = document.getElementById('stage');
            if (!s || s.hidden || !s.dataset.query || s.dataset.query === prev) return false;
            const view = s.dataset.kind === 'feedback' ? 'feedback-view' : 'preference-view';
            const b = document.querySelector('#' + view + ' .choices button');
            return b && !b.disabled;
        }""",
        arg=previous,
        timeout=QUERY_TIMEOUT_MS,
    )
    return str(page.evaluate("document.getElementById('stage').dataset.query"))


def assert_video_plays(page: Any, selector: str) -> None:
    """readyState ≥ 2 (current data), no media error, and currentTime moves."""
    page.wait_for_function(
        "(sel) => { const v = document.querySelector(sel); return v && v.readyState >= 2; }",
        arg=selector,
        timeout=30_000,
    )
    t0 = page.evaluate("(sel) => document.querySelector(sel).currentTime", selector)
    page.wait_for_function(
        "([sel, t0]) => document.querySelector(sel).currentTime !== t0",
        arg=[selector, t0],
        timeout=15_000,
    )
    assert page.evaluate("(sel) => document.querySelector(sel).error", selector) is None


def answers_in_db(server: ServerProcess) -> list[tuple[Any, ...]]:
    with sqlite3.connect(server.db_path) as db:
        return db.execute(
            "select a.query_id, a.kind, a.feedback, a.choice from answers a "
            "join queries q on q.id = a.query_id order by q.seq"
        ).fetchall()


def test_feedback_and_preferences_keyboard_only(server: ServerProcess, page: Any) -> None:
    feedback_study = server.create_study(
        name="browser feedback", task="wipe", mode="feedback", grid_rows=3, grid_cols=3, budget=5
    )
    preference_study = server.create_study(
        name="browser preferences", task="wipe", mode="preference", budget=3, clip_ticks=20
    )

    join_with_keyboard(page, server, feedback_study)
    keys = ["ArrowRight", "ArrowDown", "ArrowLeft", "+", "0"]
    expected_feedback = [1, 0, -1, 1, 0]
    seen: list[str] = []
    query = None
    for i, key in enumerate(keys):
        query = wait_for_query(page, query)
        seen.append(query)
        assert_video_plays(page, "#step-video")
        if i == 0:
            screenshot(page, "participant-feedback")
        page.keyboard.press(key)
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert page.inner_text("#completion-code").strip() not in ("", "—")

    rows = answers_in_db(server)
    assert [r[0] for r in rows] == seen
    assert [r[2] for r in rows] == expected_feedback
    assert all(r[1] == "feedback" for r in rows)

    join_with_keyboard(page, server, preference_study)
    pref_keys = ["ArrowLeft", "2", "t"]
    expected = [("choice", 0), ("choice", 1), ("tie", None)]
    pref_seen: list[str] = []
    query = None
    for i, key in enumerate(pref_keys):
        query = wait_for_query(page, query)
        pref_seen.append(query)
        for n in (1, 2):
            assert_video_plays(page, f"#pref-clips .clip-frame:nth-child({n}) video")
        if i == 0:
            screenshot(page, "participant-preference")
        page.keyboard.press(key)
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)

    rows = answers_in_db(server)
    assert len(rows) == 5 + 3  # exactly the answers given, nothing doubled
    prefs = [r for r in rows if r[0] in pref_seen]
    assert [r[0] for r in prefs] == pref_seen
    assert [(r[1], r[3]) for r in prefs] == expected
    assert page.js_errors == []


def test_answer_given_while_server_is_down_lands_once(server: ServerProcess, page: Any) -> None:
    study = server.create_study(
        name="outage", task="wipe", mode="feedback", grid_rows=3, grid_cols=3, budget=3
    )
    join_with_keyboard(page, server, study)
    first = wait_for_query(page, None)
    server.stop()
    page.keyboard.press("ArrowRight")
    page.wait_for_selector("#offline:not([hidden])", timeout=30_000)
    assert "can't be reached" in page.inner_text("#offline")
    # Nothing could have been stored while the server was down.
    assert answers_in_db(server) == []
    server.start()
    second = wait_for_query(page, first)
    assert second != first
    assert page.is_hidden("#offline")
    rows = answers_in_db(server)
    assert [(r[0], r[2]) for r in rows] == [(first, 1)]
