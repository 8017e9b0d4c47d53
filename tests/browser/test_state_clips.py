"""A whole session with clips drawn by the page (consent, tutorial, practice, feedback
steps, preferences, questionnaire) on a server backed by SQLite and by PostgreSQL; one
with MP4s (`clips: "video"`); and a browser without WebGL2, which gets the MP4 of the
same clip without an alarming word."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import TOKEN, ServerProcess
from tests.browser.helpers import (
    QUERY_TIMEOUT_MS,
    assert_clip_draws,
    join_with_keyboard,
    wait_for_query,
)
from tests.support.postgres import PostgresServer, find_pg_bin
from tests.support.server import pg_database

pytestmark = pytest.mark.browser
QUESTIONNAIRE = [
    {"kind": "likert", "id": "effort", "text": "How hard was it?", "labels": ["easy", "hard"]}
]


@pytest.fixture(params=["sqlite", "postgres"])
def any_server(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[ServerProcess]:
    """`coachlab serve` on SQLite, or on a fresh database of a real PostgreSQL server."""
    srv = ServerProcess(tmp_path)
    if request.param == "postgres":
        if find_pg_bin() is None:
            pytest.fail("PostgreSQL is not installed: the browser tests need both databases")
        pg = PostgresServer().start()
        urls = pg_database(pg)
        srv.env["COACHLAB_DATABASE_URL"] = next(urls)
        try:
            srv.start()
            yield srv
        finally:
            srv.stop()
            next(urls, None)
            pg.stop()
        return
    srv.start()
    yield srv
    srv.stop()


def _frames(page: Any) -> list[str]:
    kind = page.evaluate("document.getElementById('stage').dataset.kind")
    if kind == "feedback":
        return ["#step-frame"]
    n = page.locator("#pref-clips .clip-frame").count()
    return [f"#pref-clips .clip-frame:nth-child({i + 1})" for i in range(n)]


def _answers(server: ServerProcess, study: str) -> list[dict[str, Any]]:
    with server.api() as c:
        sid = c.get(f"/studies/{study}/sessions").json()["data"][0]["id"]
        return list(c.get(f"/sessions/{sid}/timeline").json()["entries"])


def test_a_whole_session_draws_state_clips(any_server: ServerProcess, page: Any) -> None:
    server = any_server
    study = server.create_study(
        name="drawn",
        task="wipe",
        mode="both",
        grid_rows=2,
        grid_cols=2,
        episode_steps=4,
        budget=2,
        clip_ticks=20,
        tutorial=True,
        quality={"practice_feedback": 1, "practice_preference": 1},
        questionnaire=QUESTIONNAIRE,
    )
    join_with_keyboard(page, server, study)
    page.wait_for_selector("#tutorial:not([hidden])")
    page.keyboard.press("Enter")
    page.wait_for_selector("#tutorial", state="hidden")
    query, kinds = None, []
    for _ in range(4):  # two practice queries, then a step and a preference
        query = wait_for_query(page, query)
        for frame in _frames(page):
            assert_clip_draws(page, frame, "canvas")
        kind = page.evaluate("document.getElementById('stage').dataset.kind")
        kinds.append(kind)
        page.keyboard.press("ArrowRight" if kind == "feedback" else "1")
        if page.is_visible("#practice-mark"):
            page.wait_for_selector("#practice-result:not([hidden])")
            page.keyboard.press("Enter")
    page.wait_for_selector("#questionnaire:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    page.check('input[name="effort"][value="1"]')
    page.click("#questionnaire-send")
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert sorted(kinds) == ["feedback", "feedback", "preference", "preference"]
    entries = _answers(server, study)
    assert [e["answer"] is not None for e in entries] == [True] * 4
    assert all(c["format"] == "state" for e in entries for c in e["clips"])
    assert page.js_errors == []


def test_a_video_study_plays_mp4s(server: ServerProcess, page: Any) -> None:
    study = server.create_study(
        name="video", task="wipe", mode="preference", budget=1, clip_ticks=20, clips="video"
    )
    join_with_keyboard(page, server, study)
    wait_for_query(page, None)
    for frame in _frames(page):
        assert_clip_draws(page, frame, "video")
    page.keyboard.press("t")
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert page.js_errors == []


def test_without_webgl2_the_page_plays_the_mp4_of_the_same_clip(
    server: ServerProcess, page: Any
) -> None:
    # A browser with no WebGL2: getContext("webgl2") gives null, as on old hardware.
    page.add_init_script(
        """(() => { const get = HTMLCanvasElement.prototype.getContext;
        HTMLCanvasElement.prototype.getContext = function (kind, ...rest) {
          return kind === 'webgl2' ? null : get.call(this, kind, ...rest); }; })()"""
    )
    study = server.create_study(
        name="no webgl", task="wipe", mode="feedback", grid_rows=2, grid_cols=2, budget=1
    )
    join_with_keyboard(page, server, study)
    wait_for_query(page, None)
    assert_clip_draws(page, "#step-frame", "video")
    text = page.inner_text("body").lower()
    assert not any(w in text for w in ("error", "webgl", "unsupported", "failed")), text
    page.keyboard.press("ArrowRight")
    page.wait_for_selector("#done:not([hidden])", timeout=QUERY_TIMEOUT_MS)
    assert page.js_errors == []


def _drawn(page: Any, server: ServerProcess, clip: dict[str, Any], token: str) -> list[str]:
    """sha256 of what the viewer draws for frames 0, the middle and the last of `clip`,
    read with `token` (the page sends it as the participant page does)."""
    import hashlib
    from urllib.parse import quote

    def with_token(route: Any) -> None:
        route.continue_(headers={**route.request.headers, "authorization": f"Bearer {token}"})

    page.route("**/clips/*.state", with_token)
    url = (
        f"{server.url}/static/viewer.html?manifest={quote(clip['manifest_url'])}"
        f"&clip={quote(clip['state_url'])}&width=320&height=240"
    )
    page.goto(url)
    page.wait_for_function("() => window.coachlabViewer && window.coachlabViewer.player")
    page.evaluate("() => window.coachlabViewer.ready")
    out = []
    for k in (0, clip["frames"] // 2, clip["frames"] - 1):
        page.evaluate("(k) => window.coachlabViewer.renderFrame(k)", k)
        out.append(hashlib.sha256(page.locator("#clip").screenshot()).hexdigest())
    page.unroute("**/clips/*.state")
    return out


def test_clips_and_the_replay_draw_the_same_frames_after_a_restart(
    server: ServerProcess, page: Any
) -> None:
    import httpx

    study = server.create_study(
        name="restart", task="push", mode="preference", budget=1, clip_ticks=30
    )
    with httpx.Client(base_url=f"{server.url}/api/v1", timeout=30.0) as c:
        joined = c.post(f"/studies/{study}/join", json={}).json()
        me = joined["token"]
        q = c.get("/session/next?wait_s=10", headers={"Authorization": f"Bearer {me}"}).json()
        for _ in range(20):
            if q["status"] == "ready":
                break
            q = c.get("/session/next?wait_s=10", headers={"Authorization": f"Bearer {me}"}).json()
    clip = q["query"]["clips"][0]
    with server.api() as c:
        timeline = c.get(f"/sessions/{joined['session_id']}/timeline").json()
    replay = timeline["entries"][0]["clips"][0]
    before = _drawn(page, server, clip, me)
    assert len(set(before)) == 3  # three different frames, none blank
    assert _drawn(page, server, replay, TOKEN) == before  # the replay: the same
    server.stop()
    server.start()
    assert _drawn(page, server, clip, me) == before
    assert _drawn(page, server, replay, TOKEN) == before
    assert page.js_errors == []
