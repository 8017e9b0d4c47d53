import json
from pathlib import Path

import pytest

from core.experiments import fig5


@pytest.mark.slow
def test_fig5_quick_writes_outputs_and_claims_direction(tmp_path: Path) -> None:
    summary = fig5.run(tmp_path, quick=True, seed=0)
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == summary["steps"]
    for name in ("fig5.csv", "fig5a.png", "fig5b.png", "fig5c.png", "fig5d.png"):
        assert (tmp_path / name).stat().st_size > 0
    levels = ["0.0", "0.25", "0.5", "0.75", "1.0"]
    for task in ("wipe", "push"):
        assert set(summary[task]) == set(levels)
        for level in levels:
            assert len(summary[task][level]["mean_error"]) == len(summary["steps"])
            assert len(summary[task][level]["std_error"]) == len(summary["steps"])
    wipe = summary["wipe"]
    start = wipe["0.0"]["mean_error"][0]
    finals = [wipe[level]["mean_error"][-1] for level in levels]
    assert finals[0] <= 0.5 * start  # perfect preferences halve the error
    assert finals[-1] > start  # perfectly wrong ones make it worse
    assert finals == sorted(finals)  # monotone in the wrong level
    push = summary["push"]
    start = push["0.0"]["mean_error"][0]
    finals = [push[level]["mean_error"][-1] for level in levels]
    assert finals[0] <= 0.5 * start  # perfect preferences halve the error (0.373 -> 0.181 kg)
    assert finals[-1] > start
    # Quick push finals are 0.18, 0.24, 0.46, 0.47, 0.57 kg over 4 sessions: 0.5 vs 0.75
    # is within one std (~0.2), so only every other level is asserted in order.
    assert finals[0] < finals[2] < finals[4]
