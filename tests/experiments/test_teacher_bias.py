"""The visible-outcome teacher's bias: quick mode (P as the clip controller, tiny run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.experiments import teacher_bias


def test_preferred_phi_is_the_vertex_of_the_expected_score() -> None:
    values = np.round(np.arange(0.76, 0.861, 0.01), 10)
    scores = -((values - 0.7835) ** 2)
    assert teacher_bias.preferred_phi(values, scores) == pytest.approx(0.7835)
    # At the edge of Φ: the three end candidates, at most one spacing past the middle one.
    assert teacher_bias.preferred_phi(values, -((values - 0.7) ** 2)) == pytest.approx(0.76)


@pytest.mark.slow
def test_quick_bias_is_below_a_quarter_of_the_spacing(tmp_path: Path) -> None:
    summary = teacher_bias.run(tmp_path, quick=True, seed=0)
    for task in ("wipe", "push"):
        report = summary[task]
        assert len(report["worlds"]) == 3
        assert abs(report["mean_bias"]) < 0.25 * report["spacing"], (task, report)
    assert (tmp_path / "summary.json").exists()
