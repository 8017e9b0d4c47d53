"""The tutorial, the practice queries and the question above every query, walked by
keyboard in a real Chromium against a real `coachlab serve` (clips from its workers)."""

from __future__ import annotations

import sqlite3
from typing import Any

import httpx
import pytest

from core.tasks import task_spec
from tests.browser.conftest import ServerProcess, screenshot
from tests.browser.helpers import QUERY_TIMEOUT_MS, join_with_keyboard, log_in, wait_done
from tests.browser.test_pages import axe_violations, describe

pytestmark = pytest.mark.browser

FEEDBACK_Q = "Does the sponge move onto a square it has not wiped yet?"
PREFERENCE_Q = "Which sponge stays on the desk with a gentle press?"
KEY_OF_VERDICT = {1: "ArrowRight", 0: "ArrowDown", -1: "ArrowLeft"}


def wait_for_new_query(page: Any, previous: str | None) -> str:
    """The next query on screen with its buttons enabled and its question filled in."""
    page.wait_for_function(
        """(prev) => {
            const s = document.getElementById('stage');
            if (s.hidden || !s.dataset.query || s.dataset.query === prev) return false;
            const view = s.dataset.kind === 'feedback' ? 'feedback-view' : 'preference-view';
            const b = document.querySelector('#' + view + ' .choices button');
            return b && !b.disabled && document.getElementById('question').textContent;
        }""",
        arg=previous,
        timeout=QUERY_TIMEOUT_MS,
    )
    return str(page.evaluate("document.getElementById('stage').dataset.query"))


def assert_question_visible(page: Any, text: str) -> None:
    """The question is on screen in words, inside the viewport, and names the answers."""
    assert page.is_visible("#question")
    assert page.inner_text("#question") == text
    where = page.evaluate(
        """() => {
            const r = document.getElementById('question').getBoundingClientRect();
            const kind = document.getElementById('stage').dataset.kind;
            const group = document.querySelector(
                kind === 'feedback' ? '.feedback-choices' : '#pref-choices');
            return {top: r.top, bottom: r.bottom, vh: innerHeight, height: r.height,
                    label: group.getAttribute('aria-label')};
        }"""
    )
    assert where["height"] > 10 and where["top"] >= 0 and where["bottom"] <= where["vh"], where
    assert where["label"] == text


def assert_accessible(page: Any) -> None:
    """No serious or critical axe violation on the screen as it is."""
    violations = axe_violations(page)
    assert not violations, describe(violations)


def current_query(server: ServerProcess, page: Any, study: str) -> dict[str, Any]:
    """The query on screen as the server hands it out (its practice answer included)."""
    token = page.evaluate(
        "(study) => JSON.parse(sessionStorage.getItem('coachlab.session.' + study)).token", study
    )
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30.0) as c:
        r = c.get("/session/next", headers={"Authorization": f"Bearer {token}"})
    r.raise_for_status()
    query: dict[str, Any] = r.json()["query"]
    return query


def key_for(query: dict[str, Any], right: bool) -> str:
    """The key that gives the practice query's known answer (or, `right` False, not); a
    query without one (the server found no obvious answer) takes any."""
    practice = query["practice"]
    if query["kind"] == "feedback":
        verdict = practice["expected_feedback"]
        if verdict is None:
            return KEY_OF_VERDICT[1]
        if not right:
            verdict = -1 if verdict == 1 else 1
        return KEY_OF_VERDICT[verdict]
    ids = [c["id"] for c in query["clips"]]
    if practice["expected_clip_id"] is None:
        return "1"
    position = ids.index(practice["expected_clip_id"])
    return str((position if right else 1 - position) + 1)


def expected_verdict(query: dict[str, Any], right: bool) -> str:
    """What the page says after the answer `key_for` gave."""
    practice = query["practice"]
    if practice["expected_feedback"] is None and practice["expected_clip_id"] is None:
        return "Noted:"
    return "Right:" if right else "Not quite:"


def roles_in_db(server: ServerProcess) -> list[tuple[str, str]]:
    with sqlite3.connect(server.db_path) as db:
        return db.execute(
            "select q.role, a.kind from answers a join queries q on q.id = a.query_id "
            "order by q.seq"
        ).fetchall()


def test_tutorial_practice_and_questions_by_keyboard(server: ServerProcess, page: Any) -> None:
    study = server.create_study(
        name="tutorial",
        task="wipe",
        mode="both",
        grid_rows=2,
        grid_cols=2,
        episode_steps=4,
        budget=2,
        clip_ticks=20,
        tutorial=True,
        texts={
            "feedback_question": FEEDBACK_Q,
            "preference_question": PREFERENCE_Q,
        },
        quality={"practice_feedback": 1, "practice_preference": 1},
    )
    join_with_keyboard(page, server, study)

    # The tutorial: the task's instructions (the study sets none), the good and the bad
    # example, Enter goes on.
    page.wait_for_selector("#tutorial:not([hidden])")
    assert page.evaluate("document.activeElement.id") == "tutorial-start"
    assert page.inner_text("#tutorial-text") == task_spec("wipe").texts.instructions
    for which in ("good", "bad"):
        page.wait_for_function(
            "(id) => document.getElementById(id).naturalWidth === 320",
            arg=f"example-{which}-img",
        )
        assert page.inner_text(f"#example-{which}-caption").startswith(which.capitalize())
    screenshot(page, "participant-tutorial")
    assert_accessible(page)
    page.keyboard.press("Enter")
    page.wait_for_selector("#tutorial", state="hidden")

    # Two practice queries (a step, then a preference): one answered right, one not.
    query = None
    for i, right in enumerate((True, False)):
        query = wait_for_new_query(page, query)
        shown = current_query(server, page, study)
        assert shown["id"] == query and shown["role"] == "practice"
        assert page.is_visible("#practice-mark")
        assert_question_visible(page, FEEDBACK_Q if shown["kind"] == "feedback" else PREFERENCE_Q)
        page.keyboard.press(key_for(shown, right))
        page.wait_for_selector("#practice-result:not([hidden])")
        verdict = page.inner_text("#practice-verdict")
        assert verdict == expected_verdict(shown, right), verdict
        assert page.inner_text("#practice-explanation") == shown["practice"]["explanation"]
        assert page.evaluate("document.activeElement.id") == "practice-next"
        if i == 1:
            screenshot(page, "participant-practice")
            assert_accessible(page)
        page.keyboard.press("Enter")
        page.wait_for_selector("#practice-result", state="hidden")

    # The real queries: no practice mark, no feedback after the answer, the question shown.
    for key in ("ArrowRight", "1"):
        query = wait_for_new_query(page, query)
        assert page.is_hidden("#practice-mark")
        kind = page.evaluate("document.getElementById('stage').dataset.kind")
        assert_question_visible(page, FEEDBACK_Q if kind == "feedback" else PREFERENCE_Q)
        if kind == "preference":
            screenshot(page, "participant-question")
        page.keyboard.press(key)
        assert page.is_hidden("#practice-result")
    wait_done(page)

    # Practice answers are stored as practice; the two real ones as data.
    assert roles_in_db(server) == [
        ("practice", "feedback"),
        ("practice", "choice"),
        ("learn", "feedback"),
        ("learn", "choice"),
    ]
    assert page.js_errors == []


def test_the_question_set_in_the_dashboard_is_what_the_page_shows(
    server: ServerProcess, page: Any
) -> None:
    log_in(page, server)
    page.fill("#f-name", "dashboard texts")
    page.select_option("#f-mode", "feedback")
    page.fill("#f-grid_rows", "2")
    page.fill("#f-grid_cols", "2")
    page.fill("#f-budget", "1")
    page.fill("#f-feedback_question", "  Is this a step you would take?  ")
    page.fill("#f-instructions", "Judge each move.\nNew squares are good.")
    assert page.is_checked("#f-tutorial")
    page.click("#study-form button[type=submit]")
    with server.api() as c:
        page.wait_for_function("() => document.getElementById('f-name').value === ''")
        studies = c.get("/studies").json()["data"]
    [study] = [s for s in studies if s["name"] == "dashboard texts"]
    texts = study["config"]["texts"]
    assert texts["feedback_question"] == "Is this a step you would take?"
    assert texts["instructions"] == "Judge each move. New squares are good."
    assert texts["preference_question"] is None and study["config"]["tutorial"] is True

    participant = page.context.browser.new_context(viewport={"width": 390, "height": 844})
    pg = participant.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    join_with_keyboard(pg, server, study["id"])
    pg.wait_for_selector("#tutorial:not([hidden])")
    assert pg.inner_text("#tutorial-text") == "Judge each move. New squares are good."
    pg.keyboard.press("Enter")
    wait_for_new_query(pg, None)
    assert_question_visible(pg, "Is this a step you would take?")
    pg.keyboard.press("ArrowRight")
    pg.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert errors == []
    participant.close()
