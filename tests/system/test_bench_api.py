"""`coachlab bench api`: registered, both participant profiles, and a tiny real run that
writes the keys the README quotes."""

from __future__ import annotations

from pathlib import Path

from bench.api import run_bench, study_body
from coachlab.cli import build_parser
from server.schemas import StudyCreate
from server.simulate import Behaviour

KEYS = (
    "feedback_wait_p50_s",
    "feedback_wait_p95_s",
    "preference_wait_p50_s",
    "preference_wait_p95_s",
    "first_query_p95_s",
    "join_spread_s",
    "clip_cache_hit_rate",
    "participants_served",
    "server_cpu_per_answer_ms",
    "clip_bytes_p50",
    "ready_before_answer_rate",
)


def test_bench_api_is_registered_with_both_profiles() -> None:
    args = build_parser().parse_args(["bench", "api", "--out", "x.json"])
    assert args.benchmark == "api" and args.out == Path("x.json")
    assert (args.watch, args.think_s, args.plain) == ("full", 0.5, False)
    fast = build_parser().parse_args(
        ["bench", "api", "--out", "x.json", "--think-s", "0.3", "--watch", "none"]
    )
    assert (fast.watch, fast.think_s) == ("none", 0.3)


def test_participants_watch_the_clip_before_answering_or_not() -> None:
    q = {"clips": [{"duration_s": 2.0}, {"duration_s": 1.5}]}
    assert Behaviour(watch=True, decide_s=0.5).think_s(q) == 2.5
    assert Behaviour(watch=False, decide_s=0.3).think_s(q) == 0.3


def test_the_bench_studies_are_valid_and_use_the_speed_features() -> None:
    body = StudyCreate.model_validate(study_body("b", "both", 8, 4, 1, speed=True))
    assert body.speed.pool_size == 4 and body.speed.start_states == 8
    assert body.speed.preference_ahead and body.true_phi.kind == "candidates"
    plain = StudyCreate.model_validate(study_body("b", "both", 8, 4, 1, speed=False))
    assert plain.speed.pool_size == 0 and not plain.speed.preference_ahead


def test_a_tiny_fast_run_writes_every_key() -> None:
    out = run_bench(
        participants=2,
        steps=2,
        max_participants=1,
        level_budget=2,
        behaviour=Behaviour(watch=False, decide_s=0.0, fetch_clips=True),
    )
    assert all(k in out for k in KEYS), sorted(out)
    # The page's clips: state clips downloaded as the page does, small on the wire.
    assert out["clips"] == "browser" and 0 < out["clip_bytes_p50"] <= 16 * 1024
    assert 0.0 <= out["ready_before_answer_rate"] <= 1.0
    assert out["mix"]["errors"] == []
    # Both participants found a prepared session: each got a first query.
    assert out["first_query_p95_s"] is not None and out["join_spread_s"] is not None
    assert out["feedback_wait_p95_s"] is not None and out["preference_wait_p95_s"] is not None
    assert 0.0 <= out["clip_cache_hit_rate"] <= 1.0
    assert [lv["participants"] for lv in out["levels"]] == [1]
    assert out["participant_behaviour"]["watch"] == "none"
    assert out["mix"]["answers"] == 4 and out["server_cpu_s"] > 0
