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
    assert summary["desired_heights"] == [0.72, 0.74, 0.76, 0.78, 0.80]
    spd, adm = summary["spd"], summary["admittance"]
    for key in ("mean_fz", "std_fz"):
        assert len(spd[key]) == len(adm[key]) == 5
    # Admittance presses less than SPD alone at every height, and stays safe.
    assert all(a < s for a, s in zip(adm["mean_fz"], spd["mean_fz"], strict=True))
    assert max(adm["mean_fz"]) < 60.0
    assert max(adm["max_fz"]) < 60.0
    # Deeper commanded heights press harder under admittance (force ~ K_d · depth).
    assert adm["mean_fz"] == sorted(adm["mean_fz"], reverse=True)
    rows = list(csv.DictReader((tmp_path / "fig6.csv").open()))
    assert len(rows) == 10
    assert (tmp_path / "fig6.png").stat().st_size > 10_000
