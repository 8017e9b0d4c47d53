"""`coachlab serve` without checkpoints answers at once and pretrains beside itself: the
first page does not wait minutes for pretraining (the expert P films meanwhile)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import httpx

from tests.support.harness import free_port, serve_argv, serve_env, stop_process, wait_healthy

TOKEN = "serve-first-researcher-token-0123456789"
FIRST_PAGE_S = 120.0
"""The goal: a newcomer's `make serve` shows a demo study's page within two minutes."""


def test_a_server_without_models_serves_the_demo_while_it_pretrains(tmp_path: Path) -> None:
    port = free_port()
    log = tmp_path / "serve.log"
    # No --no-pretrain: the models dir is empty, so the full pretraining starts.
    argv = [a for a in serve_argv(port, "--render-workers", "1") if a != "--no-pretrain"]
    t0 = time.monotonic()
    with log.open("w") as out:
        proc = subprocess.Popen(
            argv, env=serve_env(tmp_path, TOKEN), stdout=out, stderr=subprocess.STDOUT
        )
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc, log, FIRST_PAGE_S)
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as c:
            studies = c.get("/api/v1/studies", headers={"Authorization": f"Bearer {TOKEN}"})
            demo = studies.json()["data"][0]["id"]
            page = c.get(f"/join/{demo}")
        elapsed = time.monotonic() - t0
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        assert elapsed < FIRST_PAGE_S, elapsed
        text = log.read_text()
        assert "pretraining wipe in the background" in text
        assert "pretraining push in the background" in text
        # ... and it is running now, beside the server that already answers.
        running = subprocess.run(["pgrep", "-f", f"pretrain.*{tmp_path}"], capture_output=True)
        assert running.returncode == 0, text
    finally:
        stop_process(proc)
    # Stopping the server stops its pretraining: no `coachlab pretrain` is left running.
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", f"pretrain.*{tmp_path}"], capture_output=True)
    assert left.returncode == 1, left.stdout
