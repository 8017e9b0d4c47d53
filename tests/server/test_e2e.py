"""End to end: a real `coachlab serve` subprocess driven by simulated participants over HTTP."""

from __future__ import annotations

import itertools
import json

from server.harness import serve_subprocess
from server.simulate import simulate


def test_serve_feedback_and_preference_studies_through_http() -> None:
    with serve_subprocess() as srv:
        fb = srv.create_study(
            {
                "name": "e2e feedback",
                "task": "wipe",
                "mode": "feedback",
                "grid_rows": 2,
                "grid_cols": 2,
                "episode_steps": 3,
                "budget": 12,
                "coach_alpha": 1.0,
            }
        )
        pref = srv.create_study(
            {
                "name": "e2e preference",
                "task": "wipe",
                "mode": "preference",
                "budget": 5,
                "clip_ticks": 30,
                "sampling": "uniform",
                "si_lr": 0.5,
                "true_phi": {"kind": "fixed", "value": 0.84},
            }
        )
        (fb_run,) = simulate(srv.url, fb, "perfect", srv.token)
        (pref_run,) = simulate(srv.url, pref, "perfect", srv.token)
        assert fb_run.error is None and fb_run.answers == 12 and fb_run.completion_code
        assert pref_run.error is None and pref_run.answers == 5
        cov = fb_run.coverage_by_episode
        assert len(cov) == 4 and all(0.25 <= c <= 1.0 for c in cov)
        # Coverage rises (Fig 4a): the later episodes do at least as well as the first.
        assert max(cov[1:]) >= cov[0]
        assert len(pref_run.si_error) == 6
        with srv.client() as c:
            for study, run in ((fb, fb_run), (pref, pref_run)):
                text = c.get(f"/api/v1/studies/{study}/export").text
                rows = [json.loads(line) for line in text.splitlines()]
                assert len(rows) == run.answers
                assert len({r["answer_id"] for r in rows}) == len(rows)
                for prev, nxt in itertools.pairwise(rows):
                    assert nxt["planned_with_version"] == prev["model_version_after_id"]
        print("coverage per episode", fb_run.coverage_by_episode)
        print("SI error per step", [round(e, 3) for e in pref_run.si_error])
