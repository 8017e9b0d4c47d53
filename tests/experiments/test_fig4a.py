"""`coachlab experiment fig4a --quick`: outputs, summary keys and the claims' direction."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import pytest
import torch

from core.cli import main

torch.set_num_threads(1)


@pytest.mark.slow
def test_fig4a_quick_shows_the_claims_direction(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    assert main(["experiment", "fig4a", "--out", str(tmp_path), "--quick", "--seed", "0"]) == 0
    elapsed = time.perf_counter() - t0
    summary = json.loads((tmp_path / "summary.json").read_text())

    # The summary's required shape.
    n = len(summary["episodes"])
    assert summary["episodes"] == list(range(1, n + 1))
    for method in ("hierarchical", "pretrained_coach"):
        assert set(summary[method]) == {"mean_coverage", "std_coverage"}
        assert len(summary[method]["mean_coverage"]) == len(summary[method]["std_coverage"]) == n
    assert summary["feedback_count"]["hierarchical"] > 0
    assert summary["feedback_count"]["pretrained_coach"] > 0
    for eps in (0.1, 0.3):
        assert len(summary[f"hierarchical_mistake_{eps}"]["mean_coverage"]) == n
    assert (tmp_path / "fig4a.png").stat().st_size > 0
    with open(tmp_path / "fig4a.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["method"] for r in rows} >= {"hierarchical", "pretrained_coach"}

    # The claims' direction, even in a 12-episode, 2-seed run.
    c = summary["claims"]
    assert c["hierarchical_last5_coverage"] >= 0.9
    assert summary["feedback_count"]["hierarchical_episode_reaching_0.9"] is not None
    assert c["hierarchical_last5_coverage"] > c["hierarchical_untrained_coverage"]
    assert c["pretrained_coach_last5_coverage"] < c["hierarchical_last5_coverage"]
    assert not c["pretrained_coach_improves"]
    assert c["pretrained_coach_last5_coverage"] <= c["pretrained_coach_start_coverage"]
    # Wiping stays inside the safe band for both methods.
    assert c["max_contact_force"] < c["safe_max_force"]
    assert c["min_in_band_fraction"] > 0.99
    assert elapsed < 60, f"--quick took {elapsed:.1f} s"
