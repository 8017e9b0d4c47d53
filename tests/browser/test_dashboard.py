"""A researcher in a real Chromium: log in, create a study, watch a session, export."""

from __future__ import annotations

import csv
import io
import uuid
from typing import Any

import httpx
import pytest

from tests.browser.conftest import TOKEN, ServerProcess, screenshot

pytestmark = pytest.mark.browser


def answer_feedback(server: ServerProcess, study_id: str, n: int) -> list[str]:
    """A participant answering through the API; returns the acknowledged answer ids."""
    base = f"{server.url}/api/v1"
    with httpx.Client(base_url=base, timeout=60.0) as c:
        token = c.post(f"/studies/{study_id}/join", json={}).json()["token"]
        auth = {"Authorization": f"Bearer {token}"}
        ids: list[str] = []
        while len(ids) < n:
            nxt = c.get("/session/next", headers=auth).json()
            if nxt["status"] != "ready":
                continue
            answer_id = uuid.uuid4().hex
            r = c.post(
                "/session/answers",
                headers=auth,
                json={
                    "answer_id": answer_id,
                    "query_id": nxt["query"]["id"],
                    "feedback": 1,
                },
            )
            assert r.status_code == 201, r.text
            ids.append(answer_id)
        return ids


def assert_field_error(page: Any, field: str, text: str) -> None:
    """The error is next to its field, which is marked invalid, described by it, focused;
    nothing is left under the Create button."""
    state = page.evaluate(
        """(name) => {
            const form = document.getElementById('study-form');
            const input = form.elements.namedItem(name);
            const ids = (input.getAttribute('aria-describedby') || '').split(/\\s+/);
            const described = ids.map((id) => document.getElementById(id)?.textContent || '');
            const error = form.querySelector(`[data-for="${name}"]`);
            const a = input.getBoundingClientRect();
            const e = error.getBoundingClientRect();
            const submit = form.querySelector('button[type=submit]').getBoundingClientRect();
            return {
                invalid: input.getAttribute('aria-invalid'),
                described: described.join(' '),
                sameField: input.closest('.field') === error.closest('.field'),
                gap: e.top - a.bottom,
                overlapX: Math.min(a.right, e.right) - Math.max(a.left, e.left),
                belowSubmit: e.top >= submit.bottom,
                general: form.querySelector('[data-for="_"]').textContent,
                focused: document.activeElement === input,
            };
        }""",
        field,
    )
    assert state["invalid"] == "true", state
    assert text in state["described"], state
    assert state["sameField"], state
    assert 0 <= state["gap"] < 16 and state["overlapX"] > 0, state  # right under the field
    assert not state["belowSubmit"], state
    assert state["general"] == "", state
    assert state["focused"], state


def test_researcher_dashboard_flow(server: ServerProcess, page: Any) -> None:
    page.goto(f"{server.url}/dashboard")
    page.fill("#token", "wrong-token")
    page.press("#token", "Enter")
    page.wait_for_selector("#login-error:has-text('not accepted')")
    page.fill("#token", TOKEN)
    page.press("#token", "Enter")
    page.wait_for_selector("#app:not([hidden])")

    # The form validates like the API: an empty name is refused, a bad grid is 422.
    page.click("#study-form button[type=submit]")
    assert "name" in page.inner_text('[data-for="name"]')
    page.fill('#study-form [name="name"]', "Dashboard study")
    page.fill('#study-form [name="grid_rows"]', "1")
    page.click("#study-form button[type=submit]")
    page.wait_for_selector('#study-form [data-for="grid_rows"]:not(:empty)')
    assert_field_error(page, "grid_rows", "rows=1")
    page.fill('#study-form [name="n_way"]', "1")
    page.fill('#study-form [name="grid_rows"]', "3")
    page.click("#study-form button[type=submit]")
    page.wait_for_selector('#study-form [data-for="n_way"]:not(:empty)')
    assert_field_error(page, "n_way", "n_way=1")
    # The grid field, corrected, is no longer marked.
    assert page.get_attribute('#study-form [name="grid_rows"]', "aria-invalid") is None
    page.fill('#study-form [name="n_way"]', "2")
    page.fill('#study-form [name="grid_cols"]', "3")
    page.fill('#study-form [name="budget"]', "4")
    page.click("#study-form button[type=submit]")
    page.wait_for_selector("#studies button:has-text('Dashboard study')")
    page.wait_for_selector("#sessions-study:has-text('Dashboard study')")

    with server.api() as c:
        study = next(s for s in c.get("/studies").json()["data"] if s["name"] == "Dashboard study")
    assert study["config"]["grid_rows"] == 3 and study["config"]["budget"] == 4
    # The form keeps two sessions prepared ahead of joins; the page shows the pool.
    assert study["config"]["speed"]["pool_size"] == 2
    page.wait_for_selector("#pool-state:has-text('pool of 2')")

    acked = answer_feedback(server, study["id"], 3)
    with server.api() as c:
        session_id = c.get(f"/studies/{study['id']}/sessions").json()["data"][0]["id"]
        plot = c.get(f"/sessions/{session_id}/plots/coverage.png")
    page.wait_for_selector("#sessions tr", timeout=20_000)
    page.wait_for_function(
        "() => document.querySelector('#sessions tr td:nth-child(3)')?.textContent === '3 / 4'",
        timeout=20_000,
    )
    # The page shows the plot of the session as it is now (3 answers in): the ETag names
    # the data drawn, and the image is the PNG the server sends for it.
    page.wait_for_function(
        "([etag, n]) => { const img = document.getElementById('plot-coverage');"
        " return img.dataset.etag === etag && Number(img.dataset.bytes) === n"
        " && img.naturalWidth > 100; }",
        arg=[plot.headers["etag"], len(plot.content)],
        timeout=20_000,
    )
    # While the data stay as they are, polls are answered 304 and the image is not reloaded.
    loads = page.evaluate("Number(document.getElementById('plot-coverage').dataset.loaded)")
    with page.expect_response(lambda r: "/plots/coverage.png" in r.url) as polled:
        pass
    assert polled.value.status == 304
    assert page.evaluate("Number(document.getElementById('plot-coverage').dataset.loaded)") == loads
    screenshot(page, "dashboard")

    row = page.locator("#studies tr", has_text="Dashboard study")
    # The tables refresh every few seconds; a control with the focus keeps it.
    row.locator("button[data-export=csv]").focus()
    page.evaluate("() => { window.oldRow = document.activeElement.closest('tr'); }")
    page.wait_for_function("() => !window.oldRow.isConnected", timeout=20_000)
    focused = page.evaluate(
        "() => [document.activeElement.dataset.export, document.activeElement.isConnected]"
    )
    assert focused == ["csv", True]
    with page.expect_download() as download_info:
        row.locator("button[data-export=csv]").click()
    with open(download_info.value.path()) as fh:
        text = fh.read()
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == len(acked)
    id_column = next(k for k in rows[0] if k in ("answer_id", "id"))
    assert sorted(r[id_column] for r in rows) == sorted(acked)
    assert page.js_errors == []
