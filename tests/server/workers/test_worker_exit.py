"""A worker started by `coachlab serve` ends with it, even if the server died first."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from server.bootstrap import migrate
from server.settings import Settings
from tests.support.server import TOKEN


def test_worker_whose_parent_died_during_its_start_exits(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'coachlab.db'}"
    migrate(Settings(environment="test", database_url=url, researcher_token=TOKEN))
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()  # a parent that is already gone when the worker reads its parent's pid
    env = {
        **os.environ,
        "COACHLAB_ENVIRONMENT": "test",
        "COACHLAB_DATABASE_URL": url,
        "COACHLAB_DATA_DIR": str(tmp_path / "data"),
        "COACHLAB_RESEARCHER_TOKEN": TOKEN,
    }
    cmd = [sys.executable, "-m", "coachlab.cli", "worker", "coach", "--exit-with-parent"]
    worker = subprocess.Popen(
        [*cmd, "--parent-pid", str(gone.pid)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        out, _ = worker.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        worker.kill()
        raise AssertionError("the worker outlived its parent") from None
    assert worker.returncode == 0, out.decode()
