"""`coachlab experiment fig4a --quick`: outputs, summary keys and the claims' direction."""

from __future__ import annotations

import csv
import itertools
import json
import os
import resource
import time
from pathlib import Path

import pytest
import torch

from coachlab.cli import main

torch.set_num_threads(1)


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the worker processes)."""
    usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    return sum(u.ru_utime + u.ru_stime for u in usage)


@pytest.mark.slow
def test_fig4a_quick_shows_the_claims_direction(tmp_path: Path) -> None:
    t0, cpu0, load0 = time.perf_counter(), _cpu_seconds(), os.getloadavg()[0]
    assert main(["experiment", "fig4a", "--out", str(tmp_path), "--quick", "--seed", "0"]) == 0
    elapsed, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
    summary = json.loads((tmp_path / "summary.json").read_text())

    # The summary's required shape.
    n = len(summary["episodes"])
    assert summary["episodes"] == list(range(1, n + 1))
    for method in ("hierarchical", "pretrained_coach"):
        assert set(summary[method]) == {"mean_coverage", "std_coverage"}
        assert len(summary[method]["mean_coverage"]) == len(summary[method]["std_coverage"]) == n
    assert summary["feedback_count"]["hierarchical"] > 0
    for method, verdicts in summary["mean_verdicts"].items():  # the x-axis in verdicts
        assert len(verdicts) == n and all(b > a for a, b in itertools.pairwise(verdicts)), method
    assert summary["feedback_count"]["pretrained_coach"] > 0
    assert summary["low_level_controller"] == "expert"  # --quick never reads models/
    assert (tmp_path / "fig4a.png").stat().st_size > 0
    with open(tmp_path / "fig4a.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} >= {"hierarchical", "pretrained_coach"}

    # The claims' direction, even in a 12-episode, 2-seed run (the full run has 30 x 5).
    c = summary["claims"]
    assert c["hierarchical_reaches_0.9_within_30"]
    assert summary["feedback_count"]["hierarchical_until_0.9"] > 0
    assert c["hierarchical_last5_coverage"] > c["hierarchical_untrained_coverage"] + 0.05
    assert c["hierarchical_last5_coverage"] > c["hierarchical_first5_coverage"]
    assert c["pretrained_coach_last5_coverage"] < c["hierarchical_last5_coverage"]
    assert not c["pretrained_coach_improves"]
    assert c["pretrained_coach_last5_coverage"] <= c["pretrained_coach_start_coverage"]
    # Wiping stays inside the safe band for both methods.
    assert c["max_contact_force"] < c["safe_max_force"]
    assert c["min_in_band_fraction"] > 0.99
    # Under a minute on 2 cores: ~30 CPU-seconds over 2 worker processes. The CPU bound
    # always holds; the wall-clock one is checked when other jobs leave the cores free.
    assert cpu < 60, f"--quick used {cpu:.1f} CPU-seconds"
    if max(load0, os.getloadavg()[0]) <= (os.cpu_count() or 1):
        assert elapsed < 60, f"--quick took {elapsed:.1f} s"
