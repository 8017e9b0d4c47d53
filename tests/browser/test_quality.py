"""The dashboard's answer-quality panel in a real Chromium, after simulated participants
answered through the API: one careful, one who fails every catch and is screened out."""

from __future__ import annotations

from typing import Any

import pytest

from server.simulate import simulate
from tests.browser.conftest import TOKEN, ServerProcess, screenshot

pytestmark = pytest.mark.browser


def test_quality_panel_shows_reliability_and_exclusions(server: ServerProcess, page: Any) -> None:
    study = server.create_study(
        name="Quality study",
        task="wipe",
        mode="preference",
        budget=6,
        clip_ticks=10,
        sampling="uniform",
        true_phi={"kind": "fixed", "value": 0.81},
        seed=2,
        quality={"catch_rate": 0.5, "repeat_rate": 0.2, "max_failed_catches": 1},
    )
    (careful,) = simulate(server.url, study, "perfect", TOKEN, seed=0)
    (careless,) = simulate(server.url, study, "wrong:1.0", TOKEN, seed=1)
    assert careful.error is None and careless.error is None
    assert careful.completion_code and careless.answers < 6  # stopped at its failed catch

    page.goto(f"{server.url}/dashboard")
    page.fill("#token", TOKEN)
    page.press("#token", "Enter")
    page.click("#studies button:has-text('Quality study')")
    page.wait_for_selector("#quality-panel:not([hidden])")
    good = page.locator(f'#quality-sessions tr[data-session="{careful.session_id}"]')
    bad = page.locator(f'#quality-sessions tr[data-session="{careless.session_id}"]')
    good.wait_for(timeout=20_000)
    assert good.locator("td").nth(1).inner_text() == "complete"
    assert good.locator("td.exclusion").inner_text() == "—"
    assert bad.locator("td").nth(1).inner_text() == "screened out"
    assert "1 failed catch" in bad.locator("td.exclusion").inner_text()
    # ε as mean [low, high]: the careful participant's below the one who always errs.
    eps = [float(row.locator("td.eps").inner_text().split()[0]) for row in (good, bad)]
    assert eps[0] < 0.2 < eps[1]
    assert "catch rate 50 %" in page.inner_text("#quality-rules")
    assert "Krippendorff" in page.inner_text("#quality-alpha")
    page.locator("#quality-panel").scroll_into_view_if_needed()
    screenshot(page, "dashboard-quality")
