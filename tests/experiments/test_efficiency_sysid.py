"""The `sysid` section of `coachlab experiment efficiency` in quick mode: keys and direction."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from core.experiments.efficiency_sysid import QUICK, TEACHERS, first_within, section


def test_first_within() -> None:
    assert first_within([5.0, 3.0, 1.2, 2.0, 1.0], 1.0, 0.5) == 2
    assert first_within([5.0, 3.0, 1.2, 2.0, 1.0], 1.0, 0.5, stays=True) == 4
    assert first_within([5.0, 3.0], 1.0, 0.5) is None


def test_quick_section_keys_and_direction(tmp_path: Path) -> None:
    s = section(tmp_path, quick=True, seed=0)
    assert (tmp_path / "efficiency_sysid_wipe.png").stat().st_size > 0
    assert (tmp_path / "efficiency_sysid_push.png").stat().st_size > 0
    with open(tmp_path / "sysid_efficiency.csv") as fh:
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
