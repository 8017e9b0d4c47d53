"""A study's SI scored on fresh rollouts of each session's world (`coachlab heldout`)."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from coachlab.cli import main
from core.policy.learned import load_or_expert
from core.sysid.slices import heldout_seeds, probe_seeds
from server.models import StudySession
from server.services.blobs import npy_load
from server.services.heldout import study_heldout
from server.settings import Settings
from tests.support.server import Workers, join, next_query, preference_study


def test_a_study_is_scored_on_rollouts_it_never_saw(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    settings: Settings,
    factory: sessionmaker[Session],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
) -> None:
    body = preference_study(budget=2, true_phi={"kind": "fixed", "value": 0.803})
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()["id"]
    me = join(client, study)
    for _ in range(2):
        q = next_query(client, me, workers)
        answer = {"kind": "choice", "clip_id": q["clips"][0]["id"]}
        body = {"answer_id": uuid.uuid4().hex, "query_id": q["id"], "preference": answer}
        assert client.post("/api/v1/session/answers", json=body, headers=me).status_code == 201
    workers.drain()

    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("COACHLAB_MODELS_DIR", str(settings.models_dir))
    out = tmp_path / "heldout.json"
    assert main(["heldout", "--study", study, "--rollouts", "1", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    controller, label = load_or_expert("wipe", settings.models_dir)
    assert report["controller"] == label and report["rollouts"] == 1
    with factory() as db:
        again = study_heldout(db, study, controller, rollouts=1)
        assert again["sessions"] == report["sessions"]  # seeded: the same rollouts
        session = db.get(StudySession, report["sessions"][0]["session_id"])
        assert session is not None and session.probe_slices is not None
        own_seed, own = session.seed, npy_load(session.probe_slices)

    (row,) = report["sessions"]
    assert row["true_phi"] == pytest.approx(0.803) and row["versions"] == 3  # v0 + 2 answers
    assert row["floor"] == pytest.approx(0.003, abs=1e-9)  # 0.80 is the nearest candidate
    for part in ("start", "final"):
        assert all(np.isfinite(v) and v >= 0 for v in row[part].values())
        assert report["mean"][part] == row[part]
    # Held-out means other seeds than the probe's, so other slices than SI's own.
    seeds = heldout_seeds(own_seed, 3)
    assert not set(seeds) & set(probe_seeds(own_seed)) and len(set(seeds)) == len(seeds)
    assert row["start"]["heldout"] != row["start"]["own"] or own.size == 0


def test_unknown_studies_and_no_rollouts_are_refused(
    client: TestClient,
    researcher: dict[str, str],
    settings: Settings,
    factory: sessionmaker[Session],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(settings.data_dir))
    assert main(["heldout", "--study", "nope"]) == 2
    assert "'nope' is not in the configured database" in capsys.readouterr().err
    study = client.post("/api/v1/studies", json=preference_study(), headers=researcher)
    with factory() as db:
        with pytest.raises(ValueError, match="not in the configured database"):
            study_heldout(db, "no-such-study", None)
        with pytest.raises(ValueError, match="rollouts must be at least 1"):
            study_heldout(db, study.json()["id"], None, rollouts=0)
        with pytest.raises(ValueError, match="no session with a system-ID model"):
            study_heldout(db, study.json()["id"], None)
