"""End to end: a real `coachlab serve` subprocess driven by simulated participants over HTTP.

The server runs with checkpoints from `coachlab pretrain --task wipe --quick` (made once
per test session), so the arm runs π_actual and SI starts from its pretrained weights,
as in Fig 5.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

from server.simulate import simulate
from tests.support.harness import serve_subprocess

TRUE_PHI = 0.76
"""An edge of Φ (0.76..0.86): the quick SI pulls such sessions towards the middle
(~2 cm off), which preferences then correct. Interior values start within a few mm and
Eq 2 at p = 0.25 can settle one candidate (1 cm) away; see docs/server.md."""


def _export(srv_client: object, study: str) -> list[dict[str, object]]:
    import httpx

    assert isinstance(srv_client, httpx.Client)
    text = srv_client.get(f"/api/v1/studies/{study}/export").text
    return [json.loads(line) for line in text.splitlines()]


def _check_export(rows: list[dict[str, object]], answers: int) -> None:
    """Every acknowledged answer, once; each query planned with the version after the
    previous answer of its kind (closing the loop)."""
    assert len(rows) == answers
    assert len({r["answer_id"] for r in rows}) == len(rows)
    for kind in ("feedback", "preference"):
        same = [r for r in rows if r["query_kind"] == kind]
        for prev, nxt in itertools.pairwise(same):
            assert nxt["planned_with_version"] == prev["model_version_after_id"]


def test_serve_feedback_and_preference_studies_through_http(quick_models: Path) -> None:
    with serve_subprocess(models_dir=quick_models) as srv:
        fb = srv.create_study(
            {
                "name": "e2e feedback",
                "task": "wipe",
                "mode": "feedback",
                "grid_rows": 2,
                "grid_cols": 2,
                "episode_steps": 3,
                "budget": 15,
                "coach_variant": "coach",  # the paper's Eq 1 (the default learns in one episode)
                "coach_alpha": 10.0,
                "seed": 1,
            }
        )
        pref = srv.create_study(
            {
                "name": "e2e preference",
                "task": "wipe",
                "mode": "preference",
                "budget": 8,
                "sampling": "belief",
                # The quick SI is small and barely trained: Eq 2 over the shown pair (the
                # default update) moves it ~0.3 mm an answer at the full models' lr 0.1.
                "si_lr": 0.5,
                "true_phi": {"kind": "fixed", "value": TRUE_PHI},
                "seed": 1,
            }
        )
        (fb_run,) = simulate(srv.url, fb, "perfect", srv.token)
        (pref_run,) = simulate(srv.url, pref, "perfect", srv.token)
        print("coverage per episode", fb_run.coverage_by_episode)
        print("SI error per step", [round(e, 4) for e in pref_run.si_error])
        print("SI estimate per step", [round(e, 4) for e in pref_run.si_estimate])
        assert fb_run.error is None and fb_run.answers == 15 and fb_run.completion_code
        assert pref_run.error is None and pref_run.answers == 8
        cov = fb_run.coverage_by_episode
        assert len(cov) == 5 and all(0.25 <= c <= 1.0 for c in cov)
        # Coverage rises (Fig 4a): the last two episodes beat the first on average (a
        # big step size so 5 three-step episodes show it; the seed fixes the draws).
        assert cov[0] < 1.0
        assert sum(cov[-2:]) / 2 > cov[0]
        # SI error falls (Fig 5): one point per answer plus the pretrained start.
        err = pref_run.si_error
        assert len(err) == 9
        assert err[0] > 0.01, "the quick SI should start visibly off at an edge of Φ"
        assert err[-1] < 0.5 * err[0]
        assert pref_run.si_estimate[-1] < pref_run.si_estimate[0]  # towards 0.76
        with srv.client() as c:
            _check_export(_export(c, fb), fb_run.answers)
            _check_export(_export(c, pref), pref_run.answers)
            info = c.get(f"/api/v1/sessions/{pref_run.session_id}").json()
            assert info["controller"] == "pi_actual"


def test_serve_interleaved_study_through_http(quick_models: Path) -> None:
    """Mode 'both': feedback steps at even positions, preferences at odd ones."""
    with serve_subprocess(models_dir=quick_models) as srv:
        both = srv.create_study(
            {
                "name": "e2e both",
                "task": "wipe",
                "mode": "both",
                "grid_rows": 2,
                "grid_cols": 2,
                "episode_steps": 3,
                "budget": 8,
                "clip_ticks": 20,
                "true_phi": {"kind": "fixed", "value": TRUE_PHI},
                "seed": 2,
            }
        )
        (run,) = simulate(srv.url, both, "perfect", srv.token)
        assert run.error is None and run.answers == 8 and run.completion_code
        assert len(run.si_error) == 5  # start + 4 preferences
        assert len(run.coverage_by_episode) == 1  # 4 feedback steps: one 3-step episode
        with srv.client() as c:
            rows = _export(c, both)
            _check_export(rows, 8)
            kinds = [r["query_kind"] for r in sorted(rows, key=lambda r: int(str(r["query_seq"])))]
            assert kinds == ["feedback", "preference"] * 4
