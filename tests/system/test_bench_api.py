"""`coachlab bench api`: registered, participants pace like people, the JSON keys it writes."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from bench import run as bench_run
from coachlab.cli import build_parser
from server.simulate import Behaviour, SessionRun

KEYS = (
    "feedback_wait_p50_s",
    "feedback_wait_p95_s",
    "preference_wait_p50_s",
    "preference_wait_p95_s",
    "participants_served",
)


def test_bench_api_is_registered() -> None:
    args = build_parser().parse_args(["bench", "api", "--out", "x.json", "--decide-s", "0.2"])
    assert args.benchmark == "api" and args.out == Path("x.json") and args.decide_s == 0.2


def test_participants_watch_the_clip_before_answering() -> None:
    q = {"clips": [{"duration_s": 2.0}, {"duration_s": 1.5}]}
    assert Behaviour(watch=True, decide_s=0.5).think_s(q) == 2.5
    assert Behaviour().think_s(q) == 0.0


def test_run_bench_writes_the_keys_and_stops_at_the_first_slow_level(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    class FakeServed:
        url, token = "http://127.0.0.1:1", "t"

        def create_study(self, body: dict[str, Any]) -> str:
            return str(body["name"])

    @contextmanager
    def fake_serve(**_: Any) -> Iterator[FakeServed]:
        yield FakeServed()

    def fake_simulate(url: str, study: str, *a: Any, **kw: Any) -> list[SessionRun]:
        n = a[2] if len(a) > 2 else 1
        slow = study == "bench 4 participants"
        r = SessionRun("s", answers=4, controller="pi_actual")
        r.feedback_waits = [2.0 if slow else 0.1] * 3
        r.preference_waits = [0.5] * 3
        return [r] * n

    monkeypatch.setattr(bench_run, "serve_subprocess", fake_serve)
    monkeypatch.setattr(bench_run, "simulate", fake_simulate)
    out = bench_run.run_bench(steps=4, max_participants=8)
    assert all(k in out for k in KEYS)
    assert out["feedback_wait_p95_s"] == pytest.approx(0.1)
    assert out["participants_served"] == 2
    assert [lv["participants"] for lv in out["levels"]] == [1, 2, 4]
    assert out["participant_behaviour"]["decide_s"] == 0.5
