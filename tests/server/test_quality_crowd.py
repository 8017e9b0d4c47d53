"""A small simulated crowd through a real `coachlab serve` and `coachlab simulate --crowd`:
the server's reliability estimates rank the random teacher last (the full mix, with a
30 %-wrong teacher and 30 answers each, is the run docs/quality.md reports)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.simulate import parse_crowd, true_eps
from tests.support.harness import serve_subprocess

STUDY = {
    "name": "crowd",
    "task": "wipe",
    "mode": "preference",
    "budget": 16,
    "clip_ticks": 10,
    "sampling": "uniform",
    "true_phi": {"kind": "fixed", "value": 0.81},
    "seed": 3,
    "quality": {"catch_rate": 0.3, "repeat_rate": 0.1},
}


def test_parse_crowd() -> None:
    assert parse_crowd("perfect:4,wrong:0.3:4,random:2") == [
        ("perfect", 4),
        ("wrong:0.3", 4),
        ("random", 2),
    ]
    assert parse_crowd("bpref:beta=1,eps=0.1:3") == [("bpref:beta=1,eps=0.1", 3)]
    for bad in ("perfect", "perfect:0", "nobody:2", ""):
        with pytest.raises(ValueError):
            parse_crowd(bad)
    assert true_eps("random", 2) == 0.5 and true_eps("wrong:0.3", 2) == 0.3
    assert true_eps("perfect", 3) == 0.0 and true_eps("bpref:beta=1", 2) is None


def test_simulated_crowd_ranks_the_random_teacher_last(tmp_path: Path) -> None:
    (tmp_path / "srv").mkdir()
    with serve_subprocess(tmp_path / "srv") as srv:
        study = srv.create_study(STUDY)
        out = tmp_path / "crowd.json"
        cmd = [sys.executable, "-m", "coachlab.cli", "simulate", "--url", srv.url]
        cmd += ["--study", study, "--token", srv.token, "--seed", "1", "--out", str(out)]
        cmd += ["--crowd", "perfect:1,random:1"]
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stdout + done.stderr
    print(done.stdout)
    report = json.loads(out.read_text())
    members = {m["teacher"]: m for m in report["members"]}
    assert set(members) == {"perfect", "random"}
    assert all(m["answers"] == STUDY["budget"] for m in members.values())
    assert report["random_ranked_last"] and members["random"]["rank"] == 2
    assert members["perfect"]["eps"] < 0.1 and members["perfect"]["catch_accuracy"] == 1.0
    for m in members.values():  # each interval covers its own estimate
        assert m["eps_low"] < m["eps"] < m["eps_high"]
    # Every session saw the study's catch pairs (a fixed φ): α is read on them.
    assert report["alpha_units"] >= 1
    assert "random teachers ranked last: True" in done.stdout
