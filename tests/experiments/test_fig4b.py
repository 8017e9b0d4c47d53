import json
from pathlib import Path

import pytest

from core.experiments import fig4b


@pytest.mark.slow
def test_fig4b_quick_writes_outputs_with_the_summary_keys(tmp_path: Path) -> None:
    summary = fig4b.run(tmp_path, quick=True, seed=0)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["ground_truths"] == summary["ground_truths"]
    n = len(summary["ground_truths"])
    for key in ("osi", "ours", "ours_ce"):
        assert len(summary[key]["abs_error"]) == n
        assert all(e >= 0 for e in summary[key]["abs_error"])
    assert (tmp_path / "fig4b.png").stat().st_size > 0
    assert (tmp_path / "fig4b.csv").read_text().startswith("ground_truth,session,method")
    # All three estimate far better than guessing the middle of Φ (27 mm on average).
    for key in ("osi", "ours", "ours_ce"):
        assert summary[key]["mean_abs_error"] < 0.015
