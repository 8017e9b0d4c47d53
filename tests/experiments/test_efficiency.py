"""`coachlab experiment efficiency --quick`: outputs, summary keys and the claims' direction."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from coachlab.cli import main
from core.experiments.efficiency_sysid import QUICK, TEACHERS
from core.planner.coach import DEFAULT_ONLINE_VARIANT, UNTRAINED_ON_DESK_VARIANT


def test_efficiency_quick_shows_the_claims_direction(tmp_path: Path) -> None:
    assert main(["experiment", "efficiency", "--out", str(tmp_path), "--quick"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (tmp_path / "efficiency_4x4.png").stat().st_size > 0
    with open(tmp_path / "efficiency.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["variant"] for r in rows} == {
        "untrained",
        UNTRAINED_ON_DESK_VARIANT,
        "coach",
        DEFAULT_ONLINE_VARIANT,
    }
    assert not set(summary["eval_seeds"]) & set(summary["tuning_seeds"])

    grid = summary["coach"]["4x4"]
    for variant in ("untrained", UNTRAINED_ON_DESK_VARIANT, "coach", DEFAULT_ONLINE_VARIANT):
        for teacher in ("perfect", "wrong_0.2"):
            e = grid[variant][teacher]
            assert len(e["mean_coverage"]) == summary["episodes"]
            assert "verdicts_to_0_9" in e
    best, untrained, coach = (grid[v] for v in (DEFAULT_ONLINE_VARIANT, "untrained", "coach"))
    on_desk = grid[UNTRAINED_ON_DESK_VARIANT]
    # The winner stays at >= 0.9 within 150 verdicts; the untrained planner never does;
    # it beats it, and the untrained planner that picks goals on the desk alone, by 0.1.
    for teacher in ("perfect", "wrong_0.2"):
        assert best[teacher]["verdicts_to_0_9"] is not None
        assert best[teacher]["verdicts_to_0_9"] <= 150
        assert best[teacher]["frac_first_0_9_within_150"] >= 0.9
        for baseline in (untrained, on_desk):
            gain = best[teacher]["mean_coverage_all"] - baseline[teacher]["mean_coverage_all"]
            assert gain >= 0.1
        assert best[teacher]["max_wall_run"] == 0  # goals on the desk: never a bump
    assert untrained["perfect"]["verdicts_to_0_9"] is None
    # The paper's COACH under the same budget and seeds is slower (or never stays at 0.9).
    plain = coach["perfect"]["verdicts_to_0_9"]
    assert plain is None or plain > best["perfect"]["verdicts_to_0_9"]
    _check_sysid_section(tmp_path, summary["sysid"])


def _check_sysid_section(out: Path, s: dict[str, Any]) -> None:
    """The `sysid` section of the same quick run: keys and the direction."""
    assert (out / "efficiency_sysid_wipe.png").stat().st_size > 0
    assert (out / "efficiency_sysid_push.png").stat().st_size > 0
    with open(out / "sysid_efficiency.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["sampling"] for r in rows} == {"uniform", "belief", "infogain"}
    for task in ("wipe", "push"):
        for sampling in ("uniform", "belief", "infogain", "infogain_3way", "uniform_3way"):
            for teacher in TEACHERS:
                e = s[task][sampling][teacher]
                assert len(e["mean_error"]) == QUICK.answers + 1
                assert e["answers_to_floor"] is None or 0 <= e["answers_to_floor"] <= QUICK.answers
                assert e["floor"] > 0
        # every rule starts from the same pretrained SI in the same worlds
        starts = {s[task][k]["perfect"]["mean_error"][0] for k in ("uniform", "belief", "infogain")}
        assert len(starts) == 1
    # direction: with a perfect teacher, information-gain queries end no worse than
    # uniform ones (the area under the mean error curve, both tasks together)
    area = {
        k: sum(
            np.mean(s[t][k]["perfect"]["mean_error"]) / s[t][k]["perfect"]["floor"]
            for t in ("wipe", "push")
        )
        for k in ("uniform", "infogain")
    }
    assert area["infogain"] <= area["uniform"]
