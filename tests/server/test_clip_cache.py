"""The content-keyed clip cache: two sessions that need the same clip render it once."""

from __future__ import annotations

import uuid
from typing import Any

from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Clip, ClipCacheEntry, Query
from server.schemas import StudyConfig
from server.services.rendering import clip_key, clip_start_seed
from server.settings import Settings
from server.workers.runner import Worker
from tests.support.server import Workers, join, preference_study, ready_query

# Two candidates and one start state: every 2-way query of every session shows the same
# two clips, so only the very first query renders anything.
SHARED = preference_study(
    budget=3,
    candidates=[0.82, 0.84],
    true_phi={"kind": "fixed", "value": 0.84},
    speed={"start_states": 1},
)


def _choose(client: TestClient, me: dict[str, str], q: dict[str, Any]) -> None:
    body = {
        "answer_id": uuid.uuid4().hex,
        "query_id": q["id"],
        "preference": {"kind": "choice", "clip_id": q["clips"][0]["id"]},
    }
    assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201


def _shas(factory: sessionmaker[Session], qid: str) -> list[tuple[str, bool]]:
    with factory() as db:
        rows = db.execute(
            select(Clip.sha256, Clip.cached).where(Clip.query_id == qid).order_by(Clip.position)
        ).all()
    return [(str(s), bool(c)) for s, c in rows]


def test_sessions_that_need_the_same_clips_render_them_once(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
    settings: Settings,
) -> None:
    study = client.post("/api/v1/studies", json=SHARED, headers=researcher).json()
    first = join(client, study["id"])
    workers.drain()
    q1 = ready_query(client, first)
    rendered = _shas(factory, q1["id"])
    assert [c for _, c in rendered] == [False, False]
    # The next query shows the same clips: ready from the cache in the update's own
    # transaction, before any render worker runs.
    _choose(client, first, q1)
    sysid = Worker("sysid", settings, factory)
    sysid._setup()
    assert sysid.run_once()
    q2 = ready_query(client, first)
    assert sorted(_shas(factory, q2["id"])) == sorted((s, True) for s, _ in rendered)

    second = join(client, study["id"])
    workers.drain()
    q = ready_query(client, second)
    assert sorted(_shas(factory, q["id"])) == sorted((s, True) for s, _ in rendered)
    with factory() as db:
        entries = db.scalars(select(ClipCacheEntry)).all()
        assert len(entries) == 2 and sum(e.hits for e in entries) == 4
        # A cached clip's query has what a fresh one has: outcomes to judge, SI's slices.
        row = db.get(Query, q["id"])
        assert row is not None and row.slices and len(row.truth["clips"]) == 2
    stats = client.get(f"/api/v1/studies/{study['id']}/pool", headers=researcher).json()
    assert (stats["clips"], stats["cached_clips"]) == (6, 4)
    assert stats["clip_cache_hit_rate"] == round(4 / 6, 4)


def test_the_key_names_everything_that_decides_a_clip(settings: Settings) -> None:
    base = dict(task="wipe", true_phi=0.84, candidate=0.82, start_seed=5, ticks=10)
    key = clip_key(settings, **base)  # type: ignore[arg-type]
    assert key == clip_key(settings, **base)  # type: ignore[arg-type]
    for field, other in (
        ("true_phi", 0.83),
        ("candidate", 0.84),
        ("start_seed", 6),
        ("ticks", 11),
        ("task", "push"),
    ):
        assert clip_key(settings, **{**base, field: other}) != key, field  # type: ignore[arg-type]
    bigger = settings.model_copy(update={"render_width": 640, "render_height": 480})
    assert clip_key(bigger, **base) != key  # type: ignore[arg-type]


def test_a_study_can_fix_its_start_states() -> None:
    cfg = StudyConfig.model_validate({"task": "wipe", "speed": {"start_states": 8}})
    starts = {clip_start_seed(cfg, s) for s in range(1000)}
    assert len(starts) == 8
    free = StudyConfig.model_validate({"task": "wipe"})
    assert clip_start_seed(free, 12345) == 12345
