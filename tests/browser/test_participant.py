"""A participant, keyboard only, in a real Chromium against a real `coachlab serve`."""

from __future__ import annotations

import sqlite3
from typing import Any

import pytest

from tests.browser.conftest import ServerProcess, screenshot
from tests.browser.helpers import (
    QUERY_TIMEOUT_MS,
    Gate,
    assert_clip_draws,
    box,
    join_with_keyboard,
    wait_for_query,
)

pytestmark = pytest.mark.browser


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
        assert_clip_draws(page, "#step-frame")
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
            assert_clip_draws(page, f"#pref-clips .clip-frame:nth-child({n})")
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


def active(page: Any) -> dict[str, Any]:
    """What has the focus: its id, verdict or choice data, and whether it is the first
    answer control of the query on screen."""
    result: dict[str, Any] = page.evaluate(
        """() => {
            const el = document.activeElement;
            const kind = document.getElementById('stage').dataset.kind;
            const first = kind === 'feedback'
                ? document.querySelector('#feedback-view .choices button')
                : document.querySelector('#pref-choices button');
            return {tag: el.tagName, id: el.id, feedback: el.dataset.feedback ?? null,
                    choice: el.dataset.kind ?? null, first: el === first};
        }"""
    )
    return result


def test_focus_moves_to_each_new_querys_first_control(server: ServerProcess, page: Any) -> None:
    feedback_study = server.create_study(
        name="focus feedback", task="wipe", mode="feedback", grid_rows=3, grid_cols=3, budget=3
    )
    preference_study = server.create_study(
        name="focus preferences", task="wipe", mode="preference", budget=2, clip_ticks=20
    )
    join_with_keyboard(page, server, feedback_study)
    # Enter on the focused Good; Tab once to Neutral and Space; the Bad key.
    answers: list[list[str]] = [["Enter"], ["Tab", "Space"], ["ArrowLeft"]]
    query = None
    for keys in answers:
        query = wait_for_query(page, query)
        now = active(page)
        assert now["first"] and now["feedback"] == "1", now
        for key in keys:
            if key != "Tab":
                page.keyboard.press(key)
                continue
            page.keyboard.press(key)
            # The next Tab goes on from Good to Neutral, not from the top of the page.
            assert active(page)["feedback"] == "0", active(page)
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert page.evaluate("document.activeElement.id") == "done-title"
    assert [r[2] for r in answers_in_db(server)] == [1, 0, -1]

    join_with_keyboard(page, server, preference_study)
    query = wait_for_query(page, None)
    now = active(page)
    assert now["first"] and now["choice"] == "choice", now
    page.keyboard.press("Tab")
    assert active(page)["choice"] == "choice" and not active(page)["first"]
    page.keyboard.press("Enter")  # the right clip
    query = wait_for_query(page, query)
    now = active(page)
    assert now["first"] and now["choice"] == "choice", now
    page.keyboard.press("Enter")  # the left clip
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert page.evaluate("document.activeElement.id") == "done-title"
    rows = answers_in_db(server)
    assert sorted(r[1] for r in rows) == ["choice", "choice", "feedback", "feedback", "feedback"]
    assert page.js_errors == []


def test_preparing_shows_at_once_and_inside_the_clip_stage(
    server: ServerProcess, page: Any
) -> None:
    study = server.create_study(
        name="preparing", task="wipe", mode="preference", budget=2, clip_ticks=20
    )
    gate = Gate(page)
    gate.close()
    join_with_keyboard(page, server, study)
    # The page is waiting for its first query: the stage says so from the first moment.
    gate.wait_held()
    assert page.is_visible("#stage-wait")
    assert "Preparing" in page.inner_text("#stage")
    gate.open()
    query = wait_for_query(page, None)
    assert page.is_hidden("#stage-wait")

    gate.close()
    page.keyboard.press("t")
    gate.wait_held()
    assert page.is_visible("#preference-wait")
    assert "Preparing" in page.inner_text("#preference-wait")
    overlay = box(page, "#preference-wait")
    clips = box(page, "#pref-clips")
    # It covers the clips, not the whole window (the header, the answer buttons).
    for side in ("top", "left", "bottom", "right"):
        assert abs(overlay[side] - clips[side]) < 1.5, (overlay, clips)
    assert overlay["height"] < overlay["vh"] and overlay["top"] > box(page, "header")["bottom"]
    gate.open()
    wait_for_query(page, query)
    assert page.is_hidden("#preference-wait")
    assert page.js_errors == []
