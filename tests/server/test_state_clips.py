"""State clips: what a browser study's participants are sent, who may read it, and its
MP4 made on demand; the scene manifest as an immutable resource."""

from __future__ import annotations

import hashlib
import json

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from core.render.manifest import task_manifest
from core.render.state_clip import decode_state_clip
from server.app import create_app
from server.settings import Settings
from tests.support.server import Workers, feedback_study, join, preference_study, ready_query


def _study(client: TestClient, researcher: dict[str, str], body: dict[str, object]) -> str:
    r = client.post("/api/v1/studies", json=body, headers=researcher)
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_a_browser_study_sends_state_clips_the_page_can_decode(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = join(client, _study(client, researcher, preference_study()))
    workers.drain()
    q = ready_query(client, me)
    assert len(q["clips"]) == 2
    for c in q["clips"]:
        assert c["format"] == "state"
        r = client.get(c["state_url"], headers=me)
        assert r.status_code == 200, r.text
        clip = decode_state_clip(r.content)
        assert clip.header["frames"] == c["frames"] and clip.header["task"] == "wipe"
        assert clip.header["camera"] == "side"
        assert r.headers["etag"] and "immutable" in r.headers["cache-control"]
        assert len(r.content) <= 16 * 1024  # 10 ticks here; a 3 s clip is ~12 KB
        again = client.get(c["state_url"], headers={**me, "If-None-Match": r.headers["etag"]})
        assert again.status_code == 304
    manifest = client.get(q["clips"][0]["manifest_url"])
    assert manifest.status_code == 200
    digest, data = task_manifest("wipe")
    assert manifest.content == data and hashlib.sha256(manifest.content).hexdigest() == digest
    assert manifest.headers["etag"] == f'"{digest}"'
    assert "immutable" in manifest.headers["cache-control"]


def test_a_feedback_steps_state_clip_carries_its_grid(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = join(client, _study(client, researcher, feedback_study()))
    workers.drain()
    q = ready_query(client, me)
    (c,) = q["clips"]
    clip = decode_state_clip(client.get(c["state_url"], headers=me).content)
    grid = clip.header["grid"]
    assert (grid["rows"], grid["cols"]) == (2, 2)
    assert grid["current"] == q["feedback"]["before"]["cell"]
    assert grid["target"] == q["feedback"]["goal_cell"]
    assert clip.header["camera"] == "desk"


def test_a_participant_reads_only_its_own_sessions_clips(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    study = _study(client, researcher, preference_study())
    me, other = join(client, study), join(client, study)
    workers.drain()
    c = ready_query(client, me)["clips"][0]
    assert client.get(c["state_url"], headers=other).status_code == 404
    assert client.get(c["state_url"]).status_code == 401
    assert client.get(c["url"], headers=other).status_code == 404
    for bad in ("x.state", f"{c['id']}.exe", f"{c['id']}", "..%2Fcoachlab.db", "%00.state"):
        r = client.get(f"/api/v1/session/clips/{bad}", headers=me)
        assert r.status_code in (404, 422), (bad, r.status_code)
        assert "detail" in r.json()
    for bad in ("0" * 64 + ".json", "x.json", task_manifest("wipe")[0] + ".js"):
        assert client.get(f"/api/v1/scenes/{bad}").status_code == 404


def test_the_mp4_of_a_state_clip_is_made_on_demand_from_its_poses(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = join(client, _study(client, researcher, preference_study()))
    workers.drain()
    c = ready_query(client, me)["clips"][0]
    r = client.get(c["url"], headers=me)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/mp4" and r.content[4:8] == b"ftyp"
    assert client.get(c["url"], headers=me).content == r.content  # kept, not made again


def test_the_researchers_replay_reads_the_same_clip_bytes(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = join(client, _study(client, researcher, preference_study()))
    workers.drain()
    q = ready_query(client, me)
    sid = client.get("/api/v1/session", headers=me).json()["session_id"]
    timeline = client.get(f"/api/v1/sessions/{sid}/timeline", headers=researcher).json()
    (entry,) = [e for e in timeline["entries"] if e["query_id"] == q["id"]]
    for mine, theirs in zip(q["clips"], entry["clips"], strict=True):
        assert theirs["state_url"].startswith(f"/api/v1/sessions/{sid}/clips/")
        a = client.get(mine["state_url"], headers=me).content
        b = client.get(theirs["state_url"], headers=researcher).content
        assert a == b
    assert client.get(entry["clips"][0]["state_url"]).status_code == 401


def test_clips_and_manifest_replay_byte_for_byte_after_a_restart(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    settings: Settings,
    factory: sessionmaker[Session],
) -> None:
    me = join(client, _study(client, researcher, preference_study()))
    workers.drain()
    q = ready_query(client, me)
    before = [hashlib.sha256(client.get(c["state_url"], headers=me).content) for c in q["clips"]]
    scene = client.get(q["clips"][0]["manifest_url"]).content
    # A new app process on the same store: the same bytes (content hashes equal).
    with TestClient(create_app(settings)) as fresh:
        again = fresh.get("/api/v1/session/next", headers=me).json()["query"]
        assert [c["id"] for c in again["clips"]] == [c["id"] for c in q["clips"]]
        after = [
            hashlib.sha256(fresh.get(c["state_url"], headers=me).content) for c in again["clips"]
        ]
        assert [h.hexdigest() for h in after] == [h.hexdigest() for h in before]
        assert fresh.get(again["clips"][0]["manifest_url"]).content == scene
    assert json.loads(scene)["task"] == "wipe"


def test_a_video_study_still_gets_mp4s(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    me = join(client, _study(client, researcher, preference_study(clips="video")))
    workers.drain()
    c = ready_query(client, me)["clips"][0]
    assert c["format"] == "mp4" and c["state_url"] is None and c["manifest_url"] is None
    r = client.get(c["url"])
    assert r.status_code == 200 and r.headers["content-type"] == "video/mp4"
