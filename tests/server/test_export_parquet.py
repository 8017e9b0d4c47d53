"""Parquet exports (one table per entity) against the JSON Lines export, on SQLite and
PostgreSQL: the same answers, loadable with pandas and Hugging Face `datasets`, no
secrets, and every clip re-renderable from the exported fields alone."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path
from typing import Any

import datasets
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from coachlab.cli import main
from core.clips import PreferenceSimulator
from core.policy.learned import load_or_expert
from server.models import StudySession
from server.services.exports.tables import is_secret, without_secrets
from server.settings import Settings
from tests.support.server import (
    Workers,
    feedback_study,
    join,
    next_query,
    post_answer,
    preference_study,
)

ENTITIES = (
    "studies",
    "participants",
    "sessions",
    "queries",
    "clips",
    "answers",
    "model_versions",
    "questionnaire_answers",
    "session_quality",
)


def run_study(client: TestClient, researcher: dict[str, str], workers: Workers) -> str:
    """A 3-way preference study: two sessions answer (a choice and a tie; a choice and a
    can't-tell), a third joins and never answers."""
    body = preference_study(n_way=3)
    study: str = client.post("/api/v1/studies", json=body, headers=researcher).json()["id"]
    for second in ({"kind": "tie"}, {"kind": "cant_tell"}):
        me = join(client, study)
        q = next_query(client, me, workers)
        r = post_answer(
            client, me, q["id"], preference={"kind": "choice", "clip_id": q["clips"][2]["id"]}
        )
        assert r.status_code == 201, r.text
        q = next_query(client, me, workers)
        assert post_answer(client, me, q["id"], preference=second).status_code == 201
    join(client, study)
    workers.drain()
    return study


def _jsonl(client: TestClient, researcher: dict[str, str], study: str) -> list[dict[str, Any]]:
    r = client.get(f"/api/v1/studies/{study}/export", headers=researcher)
    assert r.status_code == 200
    return [json.loads(line) for line in r.text.splitlines()]


def test_parquet_tables_match_the_jsonl_export_and_load_in_pandas_and_datasets(
    client: TestClient, researcher: dict[str, str], workers: Workers, tmp_path: Path
) -> None:
    study = run_study(client, researcher, workers)
    rows = _jsonl(client, researcher, study)
    r = client.get(f"/api/v1/studies/{study}/export?format=parquet", headers=researcher)
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    out = tmp_path / "tables"
    zipfile.ZipFile(io.BytesIO(r.content)).extractall(out)
    schema = json.loads((out / "schema.json").read_text())

    answers = pd.read_parquet(out / "answers.parquet")
    assert len(answers) == len(rows) == 4
    assert set(answers["client_id"]) == {row["answer_id"] for row in rows}
    assert set(pd.read_parquet(out / "queries.parquet")["id"]) >= {row["query_id"] for row in rows}
    sessions = pd.read_parquet(out / "sessions.parquet")
    assert len(sessions) == 3
    # Answer quality per session, beside the entities; the agreement in schema.json.
    quality = pd.read_parquet(out / "session_quality.parquet").set_index("session_id")
    assert set(quality.index) == set(sessions["id"])
    per_session = answers.groupby("session_id").size()
    assert [int(quality.loc[s, "answered"]) for s in sessions["id"]] == [
        int(per_session.get(s, 0)) for s in sessions["id"]
    ]
    assert quality["eps_mean"].between(0, 1).all() and "alpha" in schema["agreement"]
    for name in ENTITIES:
        table = pd.read_parquet(out / f"{name}.parquet")
        assert schema["tables"][name]["rows"] == len(table)
        assert list(table.columns) == list(schema["tables"][name]["columns"])
        assert not [c for c in table.columns if is_secret(c)], name
        if not len(table):
            continue  # datasets refuses an empty file ("corresponds to no data")
        loaded = datasets.Dataset.from_parquet(
            str(out / f"{name}.parquet"), cache_dir=str(tmp_path / "hf")
        )
        assert isinstance(loaded, datasets.Dataset) and loaded.num_rows == len(table)
    assert {"sessions.token_hash", "sessions.join_key_hash", "sessions.join_token_sealed"} <= set(
        schema["left_out"]
    )
    clips = pd.read_parquet(out / "clips.parquet")
    assert len(clips) == 3 * 5  # 3 clips a query: 2 answered in each of two sessions, 1 ready
    # Each clip's fragment: T (state, action) pairs, the slice state of its task.
    for obs, acts in zip(clips["observations"], clips["actions"], strict=True):
        o, a = np.stack(obs), np.stack(acts)
        assert o.shape == (preference_study()["clip_ticks"], 9) and a.shape == (o.shape[0], 3)
    assert (
        datasets.Dataset.from_parquet(str(out / "clips.parquet"), cache_dir=str(tmp_path / "hf"))
        .features["observations"]
        .feature.feature.dtype
        == "float64"
    )


def test_coachlab_export_writes_every_format(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    settings: Settings,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    study = run_study(client, researcher, workers)
    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(settings.data_dir))
    counts = {}
    for fmt in ("jsonl", "csv", "parquet", "imitation"):
        assert (
            main(["export", "--study", study, "--format", fmt, "--out", str(tmp_path / fmt)]) == 0
        )
        counts[fmt] = json.loads(capsys.readouterr().out)["rows"]
    assert counts["jsonl"] == {"answers.jsonl": 4} and counts["csv"] == {"answers.csv": 5}
    assert counts["parquet"]["answers"] == 4 and "preference_pairs" not in counts["parquet"]
    # What the command wrote loads as it is, row for row with its JSON Lines file.
    lines = (tmp_path / "jsonl" / "answers.jsonl").read_text().splitlines()
    answers = tmp_path / "parquet" / "answers.parquet"
    assert len(pd.read_parquet(answers)) == len(lines) == 4
    hf = datasets.Dataset.from_parquet(str(answers), cache_dir=str(tmp_path / "hf"))
    assert isinstance(hf, datasets.Dataset)
    assert sorted(hf["client_id"]) == sorted(json.loads(line)["answer_id"] for line in lines)
    pairs = pq.read_table(tmp_path / "imitation" / "preference_pairs.parquet").to_pylist()
    # Two choices among 3 clips (2 pairs each, chosen first, 1.0), one tie (3 pairs at
    # 0.5), one can't-tell (none).
    assert sorted(p["preference"] for p in pairs) == [0.5] * 3 + [1.0] * 4
    clips = {
        c["id"]: c for c in pq.read_table(tmp_path / "imitation" / "clips.parquet").to_pylist()
    }
    for p in pairs:
        assert clips[p["clip1_id"]]["query_id"] == clips[p["clip2_id"]]["query_id"] == p["query_id"]
    assert main(["export", "--study", "nope", "--out", str(tmp_path / "x")]) == 2
    assert "'nope' is not in the configured database" in capsys.readouterr().err


def test_coachlab_export_videos_writes_each_clip_as_mp4_and_state(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    settings: Settings,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from core.render.state_clip import decode_state_clip

    study = run_study(client, researcher, workers)
    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(settings.data_dir))
    out = tmp_path / "v"
    args = ["export", "--study", study, "--format", "jsonl", "--out", str(out), "--videos"]
    assert main(args) == 0
    counts = json.loads(capsys.readouterr().out)["rows"]["clips"]
    states = sorted((out / "clips").glob("*.state"))
    assert counts["state"] == len(states) > 0 and counts["mp4"] == len(states)
    assert counts["scenes"] == 1
    for state in states:
        clip = decode_state_clip(state.read_bytes())
        assert (out / "clips" / "scenes" / f"{clip.header['manifest']}.json").is_file()
        assert state.with_suffix(".mp4").read_bytes()[4:8] == b"ftyp"


def test_a_clip_re_renders_from_the_export_alone(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
    settings: Settings,
    tmp_path: Path,
) -> None:
    """Film a clip again from its exported row only (task, φ values, seed, ticks,
    controller, format): the same outcome, the same fragment, the same state clip bytes."""
    from core.render.state_clip import StateRecorder

    study = run_study(client, researcher, workers)
    r = client.get(f"/api/v1/studies/{study}/export?format=parquet", headers=researcher)
    zipfile.ZipFile(io.BytesIO(r.content)).extractall(tmp_path / "tables")
    clip = pq.read_table(tmp_path / "tables" / "clips.parquet").to_pylist()[1]
    controller, label = load_or_expert(clip["task"], settings.models_dir)
    assert label == clip["controller"]
    assert clip["format"] == "state"  # the study draws its clips in the browser
    recorder = StateRecorder()
    assert recorder.fps == clip["fps"]
    sim = PreferenceSimulator(recorder, lambda _task: controller)
    again = sim.film(
        clip["task"], clip["true_phi"], clip["candidate"], clip["clip_seed"], clip["clip_ticks"]
    )
    assert again.run.outcome.to_dict() == json.loads(clip["outcome"])
    assert np.array_equal(again.run.actions, np.array(clip["actions"]))
    assert again.clip.n_frames == clip["frames"] and again.clip.key == clip["sha256"]


def test_json_documents_lose_secret_keys_at_any_depth() -> None:
    doc = {"crowd": {"salt": "s", "platform": "prolific"}, "items": [{"token_hash": "h", "n": 1}]}
    assert without_secrets(doc) == {"crowd": {"platform": "prolific"}, "items": [{"n": 1}]}
    assert not is_secret("sha256") and is_secret("participant_id_hash") and is_secret("study_salt")


def test_pooled_sessions_are_no_ones_data(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
    tmp_path: Path,
) -> None:
    """A study keeping a session ready ahead of joins: the export holds the joined session
    and its participant, not the pooled one waiting for the next join."""
    body = preference_study(speed={"pool_size": 1})
    study: str = client.post("/api/v1/studies", json=body, headers=researcher).json()["id"]
    workers.drain()
    me = join(client, study)
    q = next_query(
        client, me, workers
    )  # the join claimed the pooled session, and a new one is made
    assert post_answer(client, me, q["id"], preference={"kind": "tie"}).status_code == 201
    workers.drain()
    joined = client.get("/api/v1/session", headers=me).json()["session_id"]
    with factory() as db:
        pooled = db.scalars(
            select(StudySession.id).where(StudySession.study_id == study, StudySession.pooled)
        ).all()
    assert len(pooled) == 1 and joined not in pooled
    r = client.get(f"/api/v1/studies/{study}/export?format=parquet", headers=researcher)
    zipfile.ZipFile(io.BytesIO(r.content)).extractall(tmp_path / "tables")
    sessions = pd.read_parquet(tmp_path / "tables" / "sessions.parquet")
    assert list(sessions["id"]) == [joined] and not sessions["pooled"].any()
    people = pd.read_parquet(tmp_path / "tables" / "participants.parquet")
    assert list(people["id"]) == list(sessions["participant_id"])
    queries = pd.read_parquet(tmp_path / "tables" / "queries.parquet")
    assert set(queries["session_id"]) == {joined}
    assert len(_jsonl(client, researcher, study)) == 1


def test_feedback_steps_export_with_their_resume_state(
    client: TestClient, researcher: dict[str, str], workers: Workers, tmp_path: Path
) -> None:
    """A feedback study: answers match the JSON Lines rows, each shown step's clip row
    names its task and camera (no fragment: steps are not preference clips), and each
    shown step keeps the snapshot the next step resumes from."""
    study = client.post("/api/v1/studies", json=feedback_study(), headers=researcher).json()["id"]
    me = join(client, study)
    for verdict in (1, -1):
        q = next_query(client, me, workers)
        assert post_answer(client, me, q["id"], feedback=verdict).status_code == 201
    workers.drain()
    rows = _jsonl(client, researcher, study)
    r = client.get(f"/api/v1/studies/{study}/export?format=parquet", headers=researcher)
    zipfile.ZipFile(io.BytesIO(r.content)).extractall(tmp_path / "tables")
    answers = pd.read_parquet(tmp_path / "tables" / "answers.parquet")
    assert list(answers["client_id"]) == [row["answer_id"] for row in rows]
    assert list(answers["feedback"]) == [1, -1]
    queries = pd.read_parquet(tmp_path / "tables" / "queries.parquet")
    shown = queries[queries["status"].isin(["ready", "answered"])]
    assert len(shown) == 3 and shown["sim_state"].map(len).gt(0).all()
    clips = pd.read_parquet(tmp_path / "tables" / "clips.parquet").set_index("query_id")
    mine = clips.loc[list(shown["id"])]
    assert (mine["query_kind"] == "feedback").all() and (mine["camera"] == "desk").all()
    assert mine["observations"].isna().all() and (mine["task"] == "wipe").all()
