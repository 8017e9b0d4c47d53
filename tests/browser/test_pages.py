"""Every page, as a participant and a researcher see it: an axe audit, the console, the
focus ring, the phone layout."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import httpx
import pytest

from tests.browser.conftest import ServerProcess
from tests.browser.helpers import (
    DESKTOP,
    PHONE,
    Gate,
    assert_clip_draws,
    box,
    join_with_keyboard,
    log_in,
    wait_done,
    wait_for_query,
)

pytestmark = pytest.mark.browser

PAGES = ("consent", "preparing", "feedback", "thank-you", "preference", "dashboard")
"""In the order `walk_pages` visits them."""


def walk_pages(page: Any, server: ServerProcess, visit: Callable[[str], None]) -> None:
    """Bring each page of PAGES on screen in turn and call `visit(name)` there."""
    feedback_study = server.create_study(
        name="walk feedback", task="wipe", mode="feedback", grid_rows=3, grid_cols=3, budget=1
    )
    preference_study = server.create_study(
        name="walk preferences", task="wipe", mode="preference", budget=1, clip_ticks=20
    )
    page.goto(f"{server.url}/join/{feedback_study}")
    page.wait_for_load_state("networkidle")
    visit("consent")
    gate = Gate(page)
    gate.close()
    join_with_keyboard(page, server, feedback_study)
    gate.wait_held()
    visit("preparing")
    gate.open()
    wait_for_query(page, None)
    assert_clip_draws(page, "#step-frame")
    visit("feedback")
    page.keyboard.press("ArrowRight")
    wait_done(page)
    visit("thank-you")
    join_with_keyboard(page, server, preference_study)
    wait_for_query(page, None)
    for n in (1, 2):
        assert_clip_draws(page, f"#pref-clips .clip-frame:nth-child({n})")
    visit("preference")
    page.keyboard.press("t")
    wait_done(page)
    log_in(page, server)
    page.click("#studies button:has-text('walk feedback')")
    page.wait_for_selector("#sessions tr", timeout=20_000)
    page.wait_for_function(
        "() => document.getElementById('plot-coverage').dataset.loaded", timeout=20_000
    )
    page.wait_for_load_state("networkidle")
    visit("dashboard")


def test_no_console_errors_on_any_page(server: ServerProcess, page: Any) -> None:
    seen: list[str] = []

    def visit(name: str) -> None:
        page.wait_for_timeout(300)  # a late favicon or resource load logs after the load
        assert page.console_errors == [], f"console errors on the {name} page"
        seen.append(name)

    walk_pages(page, server, visit)
    assert tuple(seen) == PAGES
    assert page.js_errors == []


def axe_violations(page: Any) -> list[dict[str, Any]]:
    from axe_playwright_python.sync_playwright import Axe

    results = Axe().run(page)
    return [v for v in results.response["violations"] if v.get("impact") in ("serious", "critical")]


def describe(violations: list[dict[str, Any]]) -> str:
    lines = []
    for v in violations:
        targets = [" ".join(map(str, node["target"])) for node in v["nodes"]]
        lines.append(f"{v['id']} ({v['impact']}): {v['help']} -> {targets}")
    return "\n".join(lines)


def test_axe_finds_nothing_serious(server: ServerProcess, page: Any) -> None:
    found: dict[str, list[dict[str, Any]]] = {}

    def visit(name: str) -> None:
        for size in (DESKTOP, PHONE):
            page.set_viewport_size(size)
            page.wait_for_timeout(100)
            violations = axe_violations(page)
            if violations:
                found[f"{name} at {size['width']}x{size['height']}"] = violations
        page.set_viewport_size(DESKTOP)

    walk_pages(page, server, visit)
    report = "\n".join(f"{where}:\n{describe(v)}" for where, v in found.items())
    assert not found, f"axe found serious or critical violations:\n{report}"


def assert_on_screen(page: Any, selectors: list[str]) -> None:
    """Each element lies wholly inside the viewport with the page scrolled to the top."""
    page.evaluate("() => window.scrollTo(0, 0)")
    for selector in selectors:
        count = page.locator(selector).count()
        assert count, f"no element {selector}"
        for i in range(count):
            r = (
                page.locator(selector)
                .nth(i)
                .evaluate(
                    """(el) => {
                    const r = el.getBoundingClientRect();
                    return {top: r.top, left: r.left, bottom: r.bottom, right: r.right,
                            vw: innerWidth, vh: innerHeight, y: scrollY};
                }"""
                )
            )
            assert r["y"] == 0, r
            inside = r["top"] >= 0 and r["left"] >= 0
            inside = inside and r["bottom"] <= r["vh"] and r["right"] <= r["vw"]
            assert inside, f"{selector} #{i + 1} is not wholly on screen: {r}"


def test_phone_shows_clips_and_answers_without_scrolling(
    server: ServerProcess, phone_page: Any
) -> None:
    page = phone_page
    feedback_study = server.create_study(
        name="phone feedback", task="wipe", mode="feedback", grid_rows=3, grid_cols=3, budget=1
    )
    preference_study = server.create_study(
        name="phone preferences", task="wipe", mode="preference", budget=1, clip_ticks=20
    )
    join_with_keyboard(page, server, feedback_study)
    wait_for_query(page, None)
    assert_clip_draws(page, "#step-frame")
    assert_on_screen(page, ["#step-frame canvas", "#feedback-view .choices button"])
    assert page.locator("#feedback-view .choices button").count() == 3
    page.keyboard.press("ArrowRight")
    wait_done(page)

    join_with_keyboard(page, server, preference_study)
    wait_for_query(page, None)
    for n in (1, 2):
        assert_clip_draws(page, f"#pref-clips .clip-frame:nth-child({n})")
    assert page.locator("#pref-clips canvas").count() == 2
    assert_on_screen(page, ["#pref-clips canvas", "#pref-choices button"])
    # One above the other, each (nearly) the width of the page.
    clips = [box(page, f"#pref-clips .clip-frame:nth-child({n})") for n in (1, 2)]
    assert clips[1]["top"] >= clips[0]["bottom"]
    assert all(c["width"] >= 0.8 * c["vw"] for c in clips), clips
    assert page.js_errors == []


def test_dashboard_does_not_scroll_sideways_on_a_phone(
    server: ServerProcess, phone_page: Any
) -> None:
    page = phone_page
    study = server.create_study(
        name="a study with a rather long name", task="wipe", mode="feedback", budget=3
    )
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30.0) as c:
        c.post(f"/studies/{study}/join", json={}).raise_for_status()
    log_in(page, server)
    page.click("#studies button:has-text('a study with a rather long name')")
    page.wait_for_selector("#sessions tr", timeout=20_000)
    width = page.evaluate(
        "() => ({scroll: document.scrollingElement.scrollWidth, inner: innerWidth})"
    )
    assert width["scroll"] <= width["inner"], width
    # The tables keep their columns and scroll inside their own box instead.
    assert page.locator(".table-wrap #studies").count() == 1
    assert page.locator(".table-wrap #sessions").count() == 1
    assert page.js_errors == []


RING = """() => {
    const el = document.activeElement;
    if (!el || el === document.body || el === document.documentElement) return null;
    const rgba = (c) => (c.match(/[\\d.]+/g) || []).map(Number);
    let bg = [255, 255, 255];
    for (let n = el.parentElement; n; n = n.parentElement) {
        const c = rgba(getComputedStyle(n).backgroundColor);
        if (c.length === 3 || (c.length === 4 && c[3] > 0)) { bg = c; break; }
    }
    const lum = (c) => {
        const f = (v) => (v /= 255) <= 0.04045 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4;
        return 0.2126 * f(c[0]) + 0.7152 * f(c[1]) + 0.0722 * f(c[2]);
    };
    const cs = getComputedStyle(el);
    const [hi, lo] = [lum(rgba(cs.outlineColor)), lum(bg)].sort((a, b) => b - a);
    const label = (el.id ? '#' + el.id : '') + ' ' + (el.textContent || el.name || '').trim();
    window.ringIds ??= new WeakMap();
    window.ringNext ??= 0;
    if (!window.ringIds.has(el)) window.ringIds.set(el, window.ringNext++);
    return {
        key: window.ringIds.get(el),
        what: el.tagName.toLowerCase() + ' ' + label.slice(0, 40),
        style: cs.outlineStyle,
        width: parseFloat(cs.outlineWidth),
        color: cs.outlineColor,
        ratio: (hi + 0.05) / (lo + 0.05),
        visible: el.matches(':focus-visible'),
    };
}"""


def test_focus_ring_has_3_to_1_contrast_everywhere(server: ServerProcess, page: Any) -> None:
    """Tab through every control of every page: the ring is drawn, >= 2 px, >= 3:1."""
    checked: dict[str, list[dict[str, Any]]] = {}

    def visit(name: str) -> None:
        rings: list[dict[str, Any]] = []
        seen: set[int] = set()
        for _ in range(120):
            page.keyboard.press("Tab")
            ring = page.evaluate(RING)
            if ring is None:
                continue
            if ring["key"] in seen:
                break
            seen.add(ring["key"])
            rings.append(ring)
        checked[name] = rings

    walk_pages(page, server, visit)
    bad = [
        (name, r)
        for name, rings in checked.items()
        for r in rings
        if not (r["visible"] and r["style"] != "none" and r["width"] >= 2 and r["ratio"] >= 3)
    ]
    assert not bad, bad
    for name in ("consent", "feedback", "preference", "dashboard"):
        assert checked[name], f"nothing took the focus on the {name} page"
    kinds = {r["what"].split()[0] for rings in checked.values() for r in rings}
    assert {"button", "a", "input", "select"} <= kinds, kinds
