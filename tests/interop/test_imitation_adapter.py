"""imitation 1.0.1 trains on a CoachLab export: a real server and simulated participants
make the data, `coachlab export --format imitation` writes it, and the standalone
adapter, run in a second virtualenv where imitation is installed (`make test-interop`
builds it), loads the PreferenceDataset and trains imitation's reward model one step."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from server.simulate import simulate
from tests.support.harness import serve_env, serve_subprocess

ROOT = Path(__file__).resolve().parents[2]
INTEROP_PYTHON = Path(
    os.environ.get("COACHLAB_INTEROP_PYTHON", ROOT / "build" / "venv-interop" / "bin" / "python")
).absolute()  # not resolve(): the venv's python is a link to the base interpreter
ADAPTER = ROOT / "interop" / "imitation_adapter.py"

pytestmark = pytest.mark.interop


def test_imitation_trains_its_reward_model_on_an_export(tmp_path: Path) -> None:
    if not INTEROP_PYTHON.is_file():
        why = f"no interop virtualenv at {INTEROP_PYTHON}: `make test-interop` builds it"
        # As with Chromium and PostgreSQL: a skip only outside CI and when not asked for.
        if os.environ.get("CI") or "COACHLAB_INTEROP_PYTHON" in os.environ:
            pytest.fail(why)
        pytest.skip(why)
    study_body = {
        "name": "interop",
        "task": "wipe",
        "mode": "preference",
        "budget": 3,
        "n_way": 3,
        "clip_ticks": 10,
        "true_phi": {"kind": "fixed", "value": 0.84},
        "sampling": "uniform",
    }
    out = tmp_path / "export"
    (tmp_path / "serve").mkdir()
    with serve_subprocess(root=tmp_path / "serve") as srv:
        study = srv.create_study(study_body)
        runs = simulate(srv.url, study, "perfect", srv.token, sessions=2, concurrency=2)
        assert [r.error for r in runs] == [None, None]
        argv = ["export", "--study", study, "--format", "imitation", "--out", str(out)]
        export = subprocess.run(
            [sys.executable, "-m", "coachlab.cli", *argv],
            env=serve_env(srv.root, srv.token),
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert export.returncode == 0, export.stderr
    pairs = pq.read_table(out / "preference_pairs.parquet").num_rows
    assert pairs >= 2 * 3  # two sessions, three answers each, at least one pair each

    run = subprocess.run(
        [str(INTEROP_PYTHON), str(ADAPTER), str(out), "--train"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,  # nothing of the checkout on its path: the adapter stands alone
    )
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    print("adapter:", json.dumps(report))  # shown with -s: the sizes and the losses
    assert report["pairs"] == report["dataset_len"] == pairs and report["skipped"] == 0
    # 10 ticks of the wipe slice state (tool position, force, x0: 9 values) and 9 actions.
    assert report["obs_shape"] == [10, 9] and report["acts_shape"] == [9, 3]
    assert report["params_changed"] and report["loss_after"] != report["loss_before"]
