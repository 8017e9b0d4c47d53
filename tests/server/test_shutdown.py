"""`kill -TERM` of `coachlab serve` runs the same cleanup as Ctrl-C: its render worker
processes are terminated and waited for, and it exits 0, all within a few seconds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.harness import free_port, serve_env, wait_healthy
from tests.support.server import TOKEN

GONE_WITHIN_S = 3.0


def _children(pid: int) -> set[int]:
    """Every live descendant of `pid` (from /proc: no psutil needed)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if fields[0] != "Z":  # a zombie has exited already
            parents.setdefault(int(fields[1]), []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


@pytest.mark.parametrize(
    ("sig", "when"),
    [
        pytest.param(signal.SIGTERM, "right after start", id="TERM-at-start"),
        pytest.param(signal.SIGTERM, "workers loading", id="TERM-workers-loading"),
        pytest.param(signal.SIGTERM, "workers idle", id="TERM-workers-idle"),
        pytest.param(signal.SIGINT, "workers idle", id="INT-workers-idle"),  # Ctrl-C
    ],
)
def test_term_and_ctrl_c_stop_the_server_and_its_render_workers(
    tmp_path: Path, sig: signal.Signals, when: str
) -> None:
    port = free_port()
    env = serve_env(tmp_path, TOKEN)
    log = tmp_path / "serve.log"
    cmd = [sys.executable, "-m", "coachlab.cli", "serve", "--port", str(port), "--no-pretrain"]
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    kids: set[int] = set()
    try:
        wait_healthy(f"http://127.0.0.1:{port}", proc, log)
        deadline = time.monotonic() + 60
        while len(_children(proc.pid)) < 2:  # the 2 render worker processes
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        # "loading": each has started (imports done, now setting up and warming up);
        # "idle": each has finished that and waits for jobs.
        marker = {"workers loading": ") polling", "workers idle": ") ready"}.get(when)
        while marker is not None and log.read_text().count(marker) < 2:
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        kids = _children(proc.pid)
        proc.send_signal(sig)
        t0 = time.monotonic()
        try:
            rc = proc.wait(GONE_WITHIN_S)
        except subprocess.TimeoutExpired:
            proc.wait(30)
            took = time.monotonic() - t0
            raise AssertionError(f"ran {took:.1f} s after {sig.name}:\n{log.read_text()}") from None
        print(f"{sig.name}, {when}: server gone {time.monotonic() - t0:.2f} s after it")
        left = {k for k in kids if _alive(k)}
        while left and time.monotonic() - t0 < GONE_WITHIN_S:
            time.sleep(0.05)
            left = {k for k in kids if _alive(k)}
        assert not left, f"children {sorted(left)} outlived the server:\n{log.read_text()}"
        assert rc == 0, f"exit {rc} (not its own clean shutdown):\n{log.read_text()}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in kids | _children(proc.pid):
            if _alive(k):
                os.kill(k, signal.SIGKILL)
