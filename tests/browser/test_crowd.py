"""Crowd studies in a real Chromium against a real `coachlab serve`: a participant enters
through a Prolific-style link, answers (catch queries included), fills in the
questionnaire and lands on the completion URL with the study's code; one who fails two
catches lands on the screen-out code; an MTurk preview makes no session; declining
consent ends on the screen-out code."""

from __future__ import annotations

import json
import sqlite3
import time
from typing import Any

import pytest

from server.payloads import FeedbackTruth
from server.services.known_answers import known_verdict
from tests.browser.conftest import ServerProcess, open_page, screenshot
from tests.browser.helpers import QUERY_TIMEOUT_MS, log_in, wait_for_query

pytestmark = pytest.mark.browser

KEYS = {1: "ArrowRight", 0: "ArrowDown", -1: "ArrowLeft"}
LINK = "PROLIFIC_PID={pid}&STUDY_ID=pstudy&SESSION_ID={sub}"


def crowd_study(server: ServerProcess, **over: Any) -> str:
    config: dict[str, Any] = {
        "name": "crowd study",
        "task": "wipe",
        "mode": "feedback",
        "grid_rows": 3,
        "grid_cols": 3,
        "budget": 4,
        "seed": 1,
        "crowd": {
            "platform": "prolific",
            "completion_code": "C0MPLETE",
            "screen_out_code": "SCREENED",
            # The test server stands in for Prolific: the page lands on its index.
            "completion_url": f"{server.url}/?cc={{code}}",
        },
        "quality": {"catch_rate": 0.5, "max_failed_catches": 2},
        **over,
    }
    return server.create_study(**config)


def db_rows(server: ServerProcess, sql: str, *args: Any) -> list[tuple[Any, ...]]:
    with sqlite3.connect(server.db_path) as db:
        return db.execute(sql, args).fetchall()


def known(server: ServerProcess, query_id: str) -> tuple[str, int | None]:
    """The query's role and the verdict a careful person gives (None: no obvious one)."""
    role, truth = db_rows(server, "select role, truth from queries where id = ?", query_id)[0]
    step = FeedbackTruth.model_validate(json.loads(truth)).step
    assert step is not None
    return role, known_verdict(step.wall_bump, step.entered_unwiped)


def enter(page: Any, server: ServerProcess, study: str, pid: str, sub: str = "sub-1") -> None:
    page.goto(f"{server.url}/join/{study}?" + LINK.format(pid=pid, sub=sub))
    page.check("#consent")
    page.click("#start")


def wait_answers(server: ServerProcess, sid: str, n: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while db_rows(server, "select count(*) from answers where session_id = ?", sid) != [(n,)]:
        assert time.monotonic() < deadline, f"session {sid} never had {n} answers"
        time.sleep(0.1)


def session_of(page: Any, study: str) -> str:
    saved = page.evaluate(f"sessionStorage.getItem('coachlab.session.{study}')")
    return str(json.loads(saved)["session_id"])


def test_prolific_link_to_completion_with_catches_and_questionnaire(
    server: ServerProcess, browser: Any
) -> None:
    study = crowd_study(
        server,
        questionnaire=[
            {"kind": "likert", "id": "workload", "text": "How demanding was it?",
             "labels": ["very low", "very high"]},
            {"kind": "text", "id": "comments", "text": "Anything else?"},
        ],
    )  # fmt: skip
    first = open_page(browser)
    enter(first, server, study, "5f1c0ffee5f1c0ffee5f1c0f")
    query = wait_for_query(first, None)
    sid = session_of(first, study)
    first.keyboard.press(KEYS[known(server, query)[1] or 1])
    wait_answers(server, sid, 1)
    # Another tab (or a browser whose storage is gone) with the same link resumes the
    # session; the first tab's token stops working.
    page = open_page(browser)
    enter(page, server, study, "5f1c0ffee5f1c0ffee5f1c0f")
    query = wait_for_query(page, query)
    assert session_of(page, study) == sid
    first.context.close()
    roles = []
    while True:
        role, verdict = known(server, query)
        roles.append(role)
        page.keyboard.press(KEYS[verdict if verdict is not None else 1])
        page.wait_for_function(
            "(q) => document.getElementById('stage').dataset.query !== q "
            "|| !document.getElementById('questionnaire').hidden",
            arg=query,
            timeout=QUERY_TIMEOUT_MS,
        )
        if not page.is_hidden("#questionnaire"):
            break
        query = wait_for_query(page, query)
    assert "catch" in roles, roles
    assert page.inner_text("#questionnaire-items").count("very high") == 1
    screenshot(page, "participant-questionnaire")
    page.check('input[name="workload"][value="2"]')
    page.fill('textarea[name="comments"]', "Clear enough.")
    page.click("#questionnaire-send")
    page.wait_for_url(f"{server.url}/?cc=C0MPLETE", timeout=30_000)
    stored = db_rows(
        server,
        "select item_id, rating, text from questionnaire_answers where session_id = ? order by id",
        sid,
    )
    assert stored == [("workload", 2, None), ("comments", None, "Clear enough.")]
    status = db_rows(server, "select status from sessions where id = ?", sid)
    assert status == [("complete",)]
    # The platform id is stored as a hash, never in clear; a second start is refused.
    participants = db_rows(server, "select platform_id, platform_id_hash from participants")
    assert len(participants) == 1 and participants[0][0] is None
    again = open_page(browser)
    enter(again, server, study, "5f1c0ffee5f1c0ffee5f1c0f")
    again.wait_for_selector("#error:not([hidden])")
    assert "already completed" in again.inner_text("#error")
    assert page.js_errors == [] and again.js_errors == []
    page.context.close()
    again.context.close()


def test_two_failed_catches_end_on_the_screen_out_code(server: ServerProcess, page: Any) -> None:
    study = crowd_study(server, budget=10)
    enter(page, server, study, "inattentive-1")
    query = wait_for_query(page, None)
    sid = session_of(page, study)
    failed = 0
    while failed < 2:
        role, verdict = known(server, query)
        if role == "catch":
            assert verdict is not None
            failed += 1
            page.keyboard.press(KEYS[-verdict])  # the wrong answer
        else:
            page.keyboard.press(KEYS[verdict if verdict is not None else 1])
        if failed < 2:
            query = wait_for_query(page, query)
    page.wait_for_url(f"{server.url}/?cc=SCREENED", timeout=30_000)
    assert db_rows(server, "select status from sessions where id = ?", sid) == [("screened_out",)]

    def versions() -> list[tuple[Any, ...]]:
        return db_rows(
            server, "select kind, number from model_versions where session_id = ? order by id", sid
        )

    screened_at = db_rows(server, "select completed_at from sessions where id = ?", sid)[0][0]
    time.sleep(3)  # the workers have had the answers of the screening and after
    before = versions()
    late = "from answers a where a.session_id = ? and a.received_at >= ?"
    assert db_rows(server, f"select count(*) {late}", sid, screened_at) == [(1,)]
    # The answer that screened the session out (a catch) made no model version.
    made = db_rows(
        server,
        f"select mv.id from model_versions mv where mv.answer_id in (select a.id {late})",
        sid,
        screened_at,
    )
    assert made == []
    time.sleep(2)
    assert versions() == before  # nothing it answered since changes a model
    assert page.js_errors == []


def test_mturk_preview_and_declined_consent(server: ServerProcess, page: Any) -> None:
    mturk = server.create_study(
        name="mturk",
        task="wipe",
        mode="feedback",
        grid_rows=3,
        grid_cols=3,
        budget=2,
        crowd={"platform": "mturk", "completion_code": "DONE", "screen_out_code": "NOPE"},
    )
    page.goto(
        f"{server.url}/join/{mturk}?assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=H1"
        "&turkSubmitTo=https%3A%2F%2Fworkersandbox.mturk.com"
    )
    page.wait_for_selector("#preview:not([hidden])")
    assert page.is_hidden("#intro")
    page.goto(f"{server.url}/join/{mturk}?workerId=A1&hitId=H1")  # no assignmentId
    page.wait_for_selector("#error:not([hidden])")
    assert "assignmentId" in page.inner_text("#error")
    assert db_rows(server, "select count(*) from sessions") == [(0,)]

    study = crowd_study(server)
    page.goto(f"{server.url}/join/{study}?" + LINK.format(pid="decliner", sub="s9"))
    page.click("#decline")
    page.wait_for_url(f"{server.url}/?cc=SCREENED", timeout=30_000)
    rows = db_rows(server, "select s.status, p.declined_at is not null from sessions s "
                   "join participants p on p.id = s.participant_id")  # fmt: skip
    assert rows == [("screened_out", 1)]
    assert db_rows(server, "select count(*) from jobs") == [(0,)]  # nothing rendered
    assert page.js_errors == []


def test_a_crowd_study_from_the_dashboard_form(server: ServerProcess, page: Any) -> None:
    log_in(page, server)
    page.fill("#f-name", "From the form")
    page.select_option("#f-platform", "prolific")
    page.fill("#f-completion_code", "FORM-DONE")
    page.fill("#f-screen_out_code", "FORM-OUT")
    page.fill("#f-max_concurrent", "12")
    page.fill("#f-questionnaire", "not json")
    page.click("#study-form button[type=submit]")
    page.wait_for_function("() => document.getElementById('f-questionnaire-error').textContent")
    assert page.get_attribute("#f-questionnaire", "aria-invalid") == "true"
    items = [{"kind": "likert", "id": "workload", "text": "How demanding was it?"}]
    page.fill("#f-questionnaire", json.dumps(items))
    page.click("#study-form button[type=submit]")
    page.wait_for_selector("#platform-link:not([hidden])")
    url = page.inner_text("#platform-url")
    assert url.startswith(f"{server.url}/join/") and "PROLIFIC_PID={{%PROLIFIC_PID%}}" in url
    assert page.inner_text("#platform-name") == "Prolific"
    with server.api() as api:
        (study,) = [s for s in api.get("/studies").json()["data"] if s["name"] == "From the form"]
    assert study["config"]["crowd"]["completion_code"] == "FORM-DONE"
    assert study["config"]["limits"] == {
        "max_sessions": None,
        "max_concurrent": 12,
        "idle_minutes": 60,
    }
    assert [i["id"] for i in study["config"]["questionnaire"]] == ["workload"]
    assert page.js_errors == []
