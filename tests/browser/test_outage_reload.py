"""A participant who reloads while the server is down sees where they were.

The page and its scripts come back from a copy (what a proxy serving the static files,
or the browser's cache, gives while the app server is down): `StaticCopy` keeps what the
server sent and answers from it when the server cannot; every API request goes to the
real, stopped server."""

from __future__ import annotations

from typing import Any

import pytest

from tests.browser.conftest import ServerProcess
from tests.browser.helpers import join_with_keyboard, wait_for_query

pytestmark = pytest.mark.browser

ALARMING = ("Error", "Exception", "Traceback", "went wrong", "0 / 0")


class StaticCopy:
    """Pages and static files through the server while it is up, from a copy after."""

    def __init__(self, page: Any) -> None:
        self.copies: dict[str, tuple[int, dict[str, str], bytes]] = {}
        page.route("**/*", self._handle)

    def _handle(self, route: Any) -> None:
        url = route.request.url
        if "/api/" in url:
            route.continue_()
            return
        try:
            response = route.fetch()
        except Exception:
            if url not in self.copies:
                route.abort()
                return
            status, headers, body = self.copies[url]
            route.fulfill(status=status, headers=headers, body=body)
            return
        self.copies[url] = (response.status, response.headers, response.body())
        route.fulfill(response=response)


def _shown(page: Any) -> dict[str, Any]:
    return dict(
        page.evaluate(
            """() => ({
                query: document.getElementById('stage').dataset.query || null,
                kind: document.getElementById('stage').dataset.kind || null,
                stageVisible: !document.getElementById('stage').hidden,
                progress: document.getElementById('progress-box').hidden
                    ? null : document.getElementById('progress-label').textContent,
                question: document.getElementById('question').textContent,
                questionVisible: !document.getElementById('question-box').hidden,
                grid: document.querySelectorAll('#grid svg rect').length,
                text: document.body.innerText,
            })"""
        )
    )


def test_reload_during_an_outage_keeps_progress_and_query(server: ServerProcess, page: Any) -> None:
    study = server.create_study(
        name="outage reload",
        task="wipe",
        mode="feedback",
        grid_rows=3,
        grid_cols=3,
        budget=4,
        tutorial=False,
    )
    StaticCopy(page)
    join_with_keyboard(page, server, study)
    first = wait_for_query(page, None)
    page.keyboard.press("ArrowRight")
    second = wait_for_query(page, first)
    page.wait_for_function(
        "() => document.getElementById('progress-label').textContent === '1 / 4'"
    )
    before = _shown(page)
    assert before["query"] == second and before["progress"] == "1 / 4", before

    server.stop()
    page.reload()
    # The page redraws what it showed: progress, the question, the step's grid.
    page.wait_for_function(
        "(q) => document.getElementById('stage').dataset.query === q"
        " && !document.getElementById('progress-box').hidden",
        arg=second,
        timeout=30_000,
    )
    page.wait_for_selector("#offline:not([hidden])", timeout=30_000)
    after = _shown(page)
    assert after["stageVisible"] and after["questionVisible"], after
    assert after["progress"] == before["progress"], after
    assert after["question"] == before["question"] and after["kind"] == "feedback", after
    assert after["grid"] > 0, "the step's grid is not drawn"
    assert page.is_hidden("#error")
    for word in ALARMING:
        assert word not in after["text"], (word, after["text"])
    # The answer buttons wait for the server (the clip comes back with it).
    assert page.evaluate(
        "() => [...document.querySelectorAll('#feedback-view .choices button')]"
        ".every((b) => b.disabled)"
    )

    server.start()
    # Back: the same query, now answerable; the outage notice goes.
    page.wait_for_function(
        """(q) => {
            const s = document.getElementById('stage');
            const b = document.querySelector('#feedback-view .choices button');
            return s.dataset.query === q && b && !b.disabled;
        }""",
        arg=second,
        timeout=90_000,
    )
    page.wait_for_selector("#offline", state="hidden", timeout=30_000)
    page.keyboard.press("ArrowRight")
    page.wait_for_function(
        "() => document.getElementById('progress-label').textContent === '2 / 4'",
        timeout=90_000,
    )
    assert page.js_errors == []
