"""Session plots are drawn when their data change, not on every poll: ETag / 304, counted."""

from __future__ import annotations

from typing import Any

from fastapi.testclient import TestClient

from server.services.plots import PlotCache
from tests.support.server import Workers, feedback_study, post_answer


def _poll(client: TestClient, researcher: dict[str, str], url: str, etag: str | None) -> str:
    """One dashboard poll of a plot: the ETag it shows afterwards."""
    headers = dict(researcher)
    if etag is not None:
        headers["If-None-Match"] = etag
    r = client.get(url, headers=headers)
    if r.status_code == 304:
        assert etag is not None and r.content == b"" and r.headers["etag"] == etag
        return etag
    assert r.status_code == 200 and r.content.startswith(b"\x89PNG"), r.text[:200]
    assert r.headers["cache-control"] == "private, no-cache"
    return r.headers["etag"]


def test_an_open_dashboard_draws_each_plot_once_per_data_change(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    study = client.post("/api/v1/studies", json=feedback_study(budget=3), headers=researcher)
    sid_of = {}
    tokens = []
    for _ in range(2):
        r = client.post(f"/api/v1/studies/{study.json()['id']}/join", json={}).json()
        sid_of[r["token"]] = r["session_id"]
        tokens.append(r["token"])
    workers.drain()
    app: Any = client.app

    def cache() -> PlotCache:  # made on the first plot
        out: PlotCache = app.state.plot_cache
        return out

    kinds = ("coverage", "si")
    urls = [f"/api/v1/sessions/{sid_of[t]}/plots/{k}.png" for t in tokens for k in kinds]
    shown: dict[str, str | None] = dict.fromkeys(urls)
    seen: set[tuple[str, str]] = set()
    polls = changes = 0
    for _ in range(3):
        for _poll_round in range(4):  # a few polls of every plot between two answers
            for url in urls:
                shown[url] = _poll(client, researcher, url, shown[url])
                seen.add((url, str(shown[url])))
                polls += 1
        me = {"Authorization": f"Bearer {tokens[0]}"}
        q = client.get("/api/v1/session/next", headers=me).json()["query"]
        assert post_answer(client, me, q["id"], feedback=1).status_code == 201
        workers.drain()
        changes += 1
    for url in urls:
        shown[url] = _poll(client, researcher, url, shown[url])
        seen.add((url, str(shown[url])))
    renders = cache().renders
    etags = {etag for _, etag in seen}
    # One drawing per distinct state seen (plots of equal data share one: both sessions
    # start empty), so at most the two empty plots plus one per applied answer; the
    # answering session's coverage moved at least once.
    assert renders == len(etags) and 2 < renders <= 2 + changes, (renders, sorted(seen))
    assert polls >= 10 * renders / 2
    # A client without the ETag (a fresh page) gets the cached PNG: still no drawing.
    r = client.get(urls[0], headers=researcher)
    assert r.status_code == 200 and r.headers["etag"] == shown[urls[0]]
    assert cache().renders == renders
