"""`coachlab experiment legibility --quick`: agreement by gap and learning curves, seeded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.experiments.legibility import GAPS, TASKS, gap_key, run
from core.sysid.queries import AnswerModel, AnswerModelFit, infogain_query, mistake_rate
from core.tasks import candidates_for


def test_quick_run_writes_the_summary_keys(tmp_path: Path) -> None:
    summary = run(tmp_path, quick=True, seed=0)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["agreement"] == summary["agreement"]
    for task in TASKS:
        assert set(summary["agreement"][task]) == set(GAPS)
        assert all(0.0 <= v <= 1.0 for v in summary["agreement"][task].values())
        # Clips two or more candidates apart are told apart from the pixels alone.
        assert summary["agreement"][task]["3+"] >= 0.8
        for teacher in ("perfect", "pixel"):
            curve = summary["sysid"][task][teacher]["mean_error"]
            assert len(curve) == summary["config"]["sysid_steps"] + 1
            assert all(np.isfinite(curve))
        # Both curves start from the same pretrained SI in the same worlds.
        assert (
            summary["sysid"][task]["pixel"]["mean_error"][0]
            == (summary["sysid"][task]["perfect"]["mean_error"][0])
        )
    for name in ("legibility.csv", "legibility_sysid.csv", "legibility_agreement.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_gap_keys() -> None:
    assert [gap_key(g) for g in (1, 2, 3, 7)] == ["1", "2", "3+", "3+"]


def test_a_gap_aware_answer_model_asks_about_pairs_that_can_be_told_apart() -> None:
    values = candidates_for("wipe").values
    belief = np.zeros(len(values))
    belief[4:7] = (0.3, 0.4, 0.3)  # sure it is 0.80..0.82
    plain = infogain_query(belief, values, 2, AnswerModel(eps=0.05))
    hard_near = AnswerModel(eps=0.05, gap_eps=(0.45, 0.05))
    assert mistake_rate(hard_near, [5, 6]) == 0.45 and mistake_rate(hard_near, [3, 9]) == 0.05
    wide = infogain_query(belief, values, 2, hard_near)
    assert np.diff(plain)[0] == 1  # a perfect viewer: neighbours split the belief best
    assert np.diff(wide)[0] >= 2  # one who confuses neighbours: a pair it can tell apart
    fit = AnswerModelFit(gap_floor=(0.3, 0.0))
    assert fit.model().gap_eps == (0.3, fit.model().eps)


def test_fig5_takes_the_pixel_teacher_family() -> None:
    from core.experiments.fig5 import WRONG_LEVELS, session_errors
    from core.sysid.finetune import FinetuneConfig

    errs, _ = session_errors(
        "wipe", True, 0, steps=1, sessions=1, cfg=FinetuneConfig(sampling="belief"), family="pixel"
    )
    assert set(errs) == {str(w) for w in WRONG_LEVELS}
    # Every level starts from the same SI in the same world and takes one filmed answer.
    assert len({float(e["heldout"][0, 0]) for e in errs.values()}) == 1
    assert all(e["heldout"].shape == (1, 2) for e in errs.values())


def test_experiment_teachers_from_specs() -> None:
    from contextlib import ExitStack

    from core.experiments.pixel_films import FilmingPixelTeacher, preference_teacher_for
    from core.humans.base import QueryTruth
    from core.humans.preference import ClosestCandidateTeacher
    from core.policy.controller import ExpertController

    with ExitStack() as stack:
        perfect = preference_teacher_for("perfect", "wipe", ExpertController(), stack)
        pixel = preference_teacher_for("pixel", "wipe", ExpertController(), stack)
        assert perfect == ClosestCandidateTeacher()
        assert isinstance(pixel, FilmingPixelTeacher) and not pixel.needs_clips
        # It films the two candidates in the true world and prefers the one at the truth.
        truth = QueryTruth((0.76, 0.80), 0.80)
        assert pixel.prefer([], np.random.default_rng(0), truth).choice == 1
