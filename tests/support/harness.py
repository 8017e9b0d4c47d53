"""Start a real `coachlab serve` subprocess on a free loopback port with a fresh database."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def serve_env(
    root: Path,
    token: str,
    database_url: str | None = None,
    models_dir: Path | None = None,
    base: Mapping[str, str] = os.environ,
) -> dict[str, str]:
    """A `coachlab` process's environment: `base` with the test settings over it, data
    under root/data, the database SQLite there unless `database_url` names another, the
    models in `models_dir` (default root/models)."""
    return {
        **base,
        "COACHLAB_ENVIRONMENT": "test",
        "COACHLAB_RESEARCHER_TOKEN": token,
        "COACHLAB_DATA_DIR": str(root / "data"),
        "COACHLAB_DATABASE_URL": database_url or f"sqlite:///{root / 'data' / 'coachlab.db'}",
        "COACHLAB_MODELS_DIR": str(models_dir if models_dir is not None else root / "models"),
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }


def serve_argv(port: int, *args: str) -> list[str]:
    """`coachlab serve` on 127.0.0.1:`port` from this interpreter, with `args` after."""
    return [
        sys.executable,
        "-m",
        "coachlab.cli",
        "serve",
        "--host",
        "127.0.0.1",
        "--port",
        str(port),
        *args,
    ]


def reap(proc: subprocess.Popen[bytes], wait_s: float = 10.0) -> None:
    """Wait `wait_s` for `proc` to exit (after a terminate), then kill it."""
    try:
        proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def stop_process(proc: subprocess.Popen[bytes], wait_s: float = 10.0) -> None:
    """SIGTERM `proc`, and SIGKILL it if it has not exited within `wait_s`."""
    proc.terminate()
    reap(proc, wait_s)


def wait_healthy(
    url: str, proc: subprocess.Popen[bytes], log: Path, timeout_s: float = 60.0
) -> None:
    """Block until `url` answers /api/v1/health, or raise with the server's log."""
    deadline = time.monotonic() + timeout_s
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"coachlab serve exited {proc.returncode}:\n{log.read_text()}")
        try:
            if httpx.get(f"{url}/api/v1/health", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"coachlab serve did not start:\n{log.read_text()}")
        time.sleep(0.2)


@dataclass
class Served:
    url: str
    token: str
    root: Path
    log: Path

    def client(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.url, timeout=30.0, headers={"Authorization": f"Bearer {self.token}"}
        )

    def create_study(self, body: dict[str, Any]) -> str:
        with self.client() as c:
            r = c.post("/api/v1/studies", json=body)
            r.raise_for_status()
            sid: str = r.json()["id"]
            return sid


@contextmanager
def serve_subprocess(
    root: Path | None = None,
    token: str = "harness-researcher-token-0123456789",
    startup_s: float = 60.0,
    models_dir: Path | None = None,
    extra_env: dict[str, str] | None = None,
    serve_args: tuple[str, ...] = ("--no-pretrain",),
) -> Iterator[Served]:
    """`models_dir`: pretrained checkpoints to serve with (default: an empty folder, so the
    arm runs the expert P and SI starts fresh); `extra_env`: more COACHLAB_* settings."""
    tmp = None
    if root is None:
        tmp = tempfile.TemporaryDirectory(prefix="coachlab-")
        root = Path(tmp.name)
    port = free_port()
    env = {**serve_env(root, token, models_dir=models_dir), **(extra_env or {})}
    log = root / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            serve_argv(port, *serve_args),
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(url, proc, log, startup_s)
        yield Served(url, token, root, log)
    finally:
        stop_process(proc)
        if tmp is not None:
            tmp.cleanup()
