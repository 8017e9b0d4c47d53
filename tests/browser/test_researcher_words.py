"""The pages speak to people: counts in the study's own terms, no exception names.

- The demo study (made by the server on start, `server/bootstrap.py`: mode both, budget
  40, one practice step and one practice preference) walked in the browser to the end,
  practice included: the dashboard's row reads 40 / 40, the practice apart.
- The dashboard and the participant page show no exception name in visible text, on a
  server without trained models (the arm runs the expert; the stored controller label
  names the missing checkpoint's error), and on one with the models of the default
  models directory where there are some.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from core.policy.learned import checkpoint_path
from tests.browser.conftest import ServerProcess
from tests.browser.helpers import QUERY_TIMEOUT_MS, join_with_keyboard, log_in, wait_for_query

pytestmark = pytest.mark.browser

EXCEPTION_WORDS = re.compile(r"Error:|Exception|Traceback|FileNotFoundError|\w+Error\b")
KEYS = {"feedback": "ArrowRight", "preference": "1"}


def demo_wipe(server: ServerProcess) -> dict[str, Any]:
    with server.api() as c:
        studies = c.get("/studies").json()["data"]
    return next(s for s in studies if s["is_demo"] and s["task"] == "wipe")


def visible_text(page: Any) -> str:
    return str(page.evaluate("document.body.innerText"))


def assert_no_exception_names(page: Any, where: str) -> None:
    found = EXCEPTION_WORDS.findall(visible_text(page))
    assert not found, f"{where} shows {found}:\n{visible_text(page)}"


def walk_to_the_end(page: Any) -> int:
    """Answer every query (practice feedback too) by keyboard until the thank-you."""
    page.wait_for_selector("#tutorial:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    page.keyboard.press("Enter")
    answered, query = 0, None
    while True:
        page.wait_for_function(
            """(prev) => {
                if (!document.getElementById('done').hidden) return true;
                if (!document.getElementById('practice-result').hidden) return true;
                const s = document.getElementById('stage');
                if (s.hidden || !s.dataset.query || s.dataset.query === prev) return false;
                const view = s.dataset.kind === 'feedback' ? 'feedback-view' : 'preference-view';
                const b = document.querySelector('#' + view + ' .choices button');
                return b && !b.disabled;
            }""",
            arg=query,
            timeout=QUERY_TIMEOUT_MS,
        )
        if page.is_visible("#done"):
            return answered
        if page.is_visible("#practice-result"):
            page.keyboard.press("Enter")
            page.wait_for_selector("#practice-result", state="hidden")
            continue
        query = page.evaluate("document.getElementById('stage').dataset.query")
        page.keyboard.press(KEYS[page.evaluate("document.getElementById('stage').dataset.kind")])
        answered += 1


def show_study(page: Any, name: str) -> None:
    page.locator("#studies button.study-name", has_text=name).click()
    page.wait_for_selector(f"#sessions-study:has-text('{name[:20]}')")


def test_demo_study_to_the_end_reads_budget_of_budget(server: ServerProcess, page: Any) -> None:
    study = demo_wipe(server)
    budget = study["config"]["budget"]
    quality = study["config"]["quality"]
    practice = quality["practice_feedback"] + quality["practice_preference"]
    assert practice > 0, "the demo study should open with practice queries"
    join_with_keyboard(page, server, study["id"])
    answered = walk_to_the_end(page)
    assert answered == budget + practice
    assert page.inner_text("#progress-label") == f"{budget} / {budget}"
    assert_no_exception_names(page, "the participant page")

    dash = page.context.new_page()
    log_in(dash, server)
    show_study(dash, study["name"])
    cell = dash.locator("#sessions tr td:nth-child(3)").first
    dash.wait_for_function(
        "(want) => document.querySelector('#sessions tr td:nth-child(3)')"
        "?.textContent.startsWith(want)",
        arg=f"{budget} / {budget}",
        timeout=30_000,
    )
    text = cell.inner_text()
    assert text.splitlines()[0] == f"{budget} / {budget}", text
    assert f"{practice} practice" in text, text
    assert dash.inner_text("#sessions tr td:nth-child(2)").strip() == "complete"
    assert_no_exception_names(dash, "the dashboard")


def _pages_show_no_exception_names(server: ServerProcess, page: Any) -> None:
    study = demo_wipe(server)
    join_with_keyboard(page, server, study["id"])
    page.wait_for_selector("#tutorial:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    page.keyboard.press("Enter")
    wait_for_query(page, None)
    assert_no_exception_names(page, "the participant page")

    dash = page.context.new_page()
    log_in(dash, server)
    show_study(dash, study["name"])
    # The controller is named once the first clip is rendered (a query was shown).
    dash.wait_for_function(
        "() => { const c = document.querySelector('#sessions tr td:nth-child(4)');"
        " return c && !c.textContent.startsWith('not chosen'); }",
        timeout=30_000,
    )
    controller = dash.inner_text("#sessions tr td:nth-child(4)")
    assert "pi_actual" not in controller and "unavailable" not in controller, controller
    dash.wait_for_selector("#plots:not([hidden])")
    assert_no_exception_names(dash, "the dashboard")
    assert page.js_errors == []


def test_no_exception_names_without_models(server: ServerProcess, page: Any) -> None:
    _pages_show_no_exception_names(server, page)
    controller = page.context.pages[-1].inner_text("#sessions tr td:nth-child(4)")
    assert (
        controller == "expert controller (no trained policy: run `coachlab pretrain --task wipe`)"
    )


def test_no_exception_names_with_models(tmp_path: Path, page: Any) -> None:
    """With the default models directory's checkpoints, or (none there) tiny ones made
    for the test (`coachlab pretrain --task wipe --quick`, ~10 s): real checkpoints the
    server loads either way."""
    policy = checkpoint_path("wipe", "policy")
    models = policy.parent
    if not policy.is_file():
        models = tmp_path / "models"
        cmd = [sys.executable, "-m", "coachlab.cli", "pretrain", "--task", "wipe", "--quick"]
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        subprocess.run([*cmd, "--models-dir", str(models)], env=env, check=True, timeout=300)
    srv = ServerProcess(tmp_path)
    srv.env["COACHLAB_MODELS_DIR"] = str(models)
    srv.start()
    try:
        _pages_show_no_exception_names(srv, page)
        controller = page.context.pages[-1].inner_text("#sessions tr td:nth-child(4)")
        assert controller == "trained policy (π_actual)"
    finally:
        srv.stop()
