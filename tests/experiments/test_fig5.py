import json
from pathlib import Path

import pytest

from core.experiments import fig5

LEVELS = ["0.0", "0.25", "0.5", "0.75", "1.0"]


@pytest.mark.slow
def test_fig5_quick_writes_outputs_and_claims_direction(tmp_path: Path) -> None:
    summary = fig5.run(tmp_path, quick=True, seed=0)
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == summary["steps"]
    for name in ("fig5.csv", "fig5a.png", "fig5b.png", "fig5c.png", "fig5d.png"):
        assert (tmp_path / name).stat().st_size > 0
    for task in ("wipe", "push"):
        assert set(summary[task]) == {*LEVELS, "floor"}
        setup = summary["config"]["setups"][task]
        assert len(setup["session_seeds"]) == summary["config"]["sessions"]
        for level in LEVELS:
            keys = ("mean_error", "std_error", "own_mean_error", "distribution_mean_error")
            for key in (*keys, "mode_mean_error"):
                assert len(summary[task][level][key]) == len(summary["steps"])
            for key in ("sessions_worse", "mode_sessions_worse"):
                assert 0 <= summary[task][level][key] <= summary["config"]["sessions"]
        # Held-out errors: perfect preferences reduce the error, perfectly wrong ones
        # end above the start and above the perfect teacher's end.
        held = summary[task]
        start = held["0.0"]["mean_error"][0]
        finals = [held[level]["mean_error"][-1] for level in LEVELS]
        assert finals[0] < start, (task, start, finals)
        assert finals[-1] > start, (task, start, finals)
        assert finals[0] < finals[2] and finals[0] < finals[4], (task, finals)
