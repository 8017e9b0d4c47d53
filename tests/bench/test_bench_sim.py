"""The sim benchmark writes its JSON keys (timings are for `make bench`, not asserted)."""

from __future__ import annotations

import json
from pathlib import Path

from coachlab.cli import main


def test_bench_sim_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "sim", "--out", str(out), "--repeats", "1", "--ticks", "20"]) == 0
    result = json.loads(out.read_text())
    for key in ("raw_steps_per_s", "stack_steps_per_s", "ratio"):
        assert result[key] > 0
    assert result["ratio"] == result["stack_steps_per_s"] / result["raw_steps_per_s"]
    # The raw loop replays the stack's own trajectory exactly, in contact.
    assert result["replay_max_qpos_error"] < 1e-9
    assert result["mean_raw_contacts"] >= 1
