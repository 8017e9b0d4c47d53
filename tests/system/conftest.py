"""The server fixtures (`tests/support/server.py`) for the system tests: e2e, faults, fuzz,
and `quick_models`: checkpoints from `coachlab pretrain --task wipe --quick`."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.server import *  # noqa: F403  (pytest finds the fixtures by name)


@pytest.fixture(scope="session")
def quick_models(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`coachlab pretrain --task wipe --quick` once per test session (~10 s)."""
    out = tmp_path_factory.mktemp("models")
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-m", "coachlab.cli", "pretrain", "--task", "wipe", "--quick"]
    subprocess.run([*cmd, "--models-dir", str(out)], env=env, check=True, timeout=120)
    assert (out / "wipe_policy.pt").is_file() and (out / "wipe_si.pt").is_file()
    return out
