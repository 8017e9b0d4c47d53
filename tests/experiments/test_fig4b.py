import json
from pathlib import Path

import pytest

from core.experiments import fig4b


@pytest.mark.slow
def test_fig4b_quick_writes_outputs_and_claims_direction(tmp_path: Path) -> None:
    summary = fig4b.run(tmp_path, quick=True, seed=0)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["ground_truths"] == summary["ground_truths"]
    truths = summary["ground_truths"]
    n = len(truths)
    # Continuous truths: between the 1 cm candidates, not on them.
    assert all(min(abs(t - 0.76 - 0.01 * k) for k in range(11)) > 1e-6 for t in truths)
    assert summary["config"]["truth_seed"] == 11
    assert len(summary["config"]["session_seeds"]) == n * summary["config"]["sessions_per_truth"]
    for key in ("osi", "ours", "ours_ce"):
        assert len(summary[key]["abs_error"]) == len(summary[key]["own_abs_error"]) == n
        assert all(e >= 0 for e in summary[key]["abs_error"])
    assert len(summary["floor"]["abs_error"]) == n
    assert (tmp_path / "fig4b.png").stat().st_size > 0
    assert (tmp_path / "fig4b.csv").read_text().startswith("ground_truth,session,method")
    # Held-out errors: both preference losses beat OSI (same data, same continuous
    # training), all three beat guessing the middle of Φ (~25 mm).
    osi = summary["osi"]["mean_abs_error"]
    assert summary["ours"]["mean_abs_error"] < osi
    assert summary["ours_ce"]["mean_abs_error"] < osi
    assert osi < 0.015
