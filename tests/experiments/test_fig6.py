"""Fig 6 quick mode: the claim's direction and the output files."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from coachlab.cli import main


def test_fig6_quick_claims(tmp_path: Path) -> None:
    assert main(["experiment", "fig6", "--out", str(tmp_path), "--quick"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["table_height"] == 0.81
    assert summary["desired_heights"] == [0.60, 0.70, 0.80]
    spd, adm = summary["spd"], summary["admittance"]
    for key in ("mean_fz", "std_fz", "max_fz"):
        assert len(spd[key]) == len(adm[key]) == 3
    # Admittance presses less than SPD alone at every height, and stays safe.
    assert all(a < s for a, s in zip(adm["mean_fz"], spd["mean_fz"], strict=True))
    assert max(adm["mean_fz"]) < 60.0
    # The max includes the descent and first contact: 21 cm deep stays under the limit.
    assert max(adm["max_fz"]) < 60.0
    # SPD alone at 21 cm deep is far above it.
    assert spd["max_fz"][0] > 100.0
    # Deeper presses harder until the force limit holds the press (force ~ K_d · depth,
    # saturated at 30 N): 0.80 m presses ~4 N, 0.70 and 0.60 m near the limit.
    assert adm["mean_fz"][2] < 10.0 < adm["mean_fz"][1]
    assert abs(adm["mean_fz"][0] - adm["mean_fz"][1]) < 3.0
    rows = list(csv.DictReader((tmp_path / "fig6.csv").open()))
    assert len(rows) == 6
    assert (tmp_path / "fig6.png").stat().st_size > 10_000
