"""Job dedupe keys: every kind round-trips through the exact string stored rows hold."""

from __future__ import annotations

import pytest

from server.services.job_keys import JobKey, KeyKind
from server.statuses import QueryKind

SID, QID = "5e55", "9e1"
ROUND_TRIPS = [
    (JobKey.feedback_ahead(SID, 3), f"fb:{SID}:3"),
    (JobKey.feedback_branch(SID, 3, 2), f"fb:{SID}:3:2"),
    (JobKey.feedback_more(SID, 0, 1), f"fbspec:{SID}:0:1"),
    (JobKey.preference_clip(QID, 1), f"pref:{QID}:1"),
    (JobKey.stream_init(QueryKind.FEEDBACK, SID), f"init:feedback:{SID}"),
    (JobKey.stream_init(QueryKind.PREFERENCE, SID), f"init:preference:{SID}"),
    (JobKey.answer("a1b2c3d4"), "answer:a1b2c3d4"),
    (JobKey.answer("client:retry-1.2_x"), "answer:client:retry-1.2_x"),
]


@pytest.mark.parametrize(("key", "text"), ROUND_TRIPS, ids=[t for _, t in ROUND_TRIPS])
def test_round_trip(key: JobKey, text: str) -> None:
    assert key.render() == text and str(key) == text
    assert JobKey.parse(text) == key


def test_what_the_key_says() -> None:
    branch = JobKey.parse(f"fb:{SID}:3:2")
    assert (branch.kind, branch.session_id, branch.seq, branch.move) == (
        KeyKind.FEEDBACK_BRANCH,
        SID,
        3,
        2,
    )
    assert not branch.speculative and branch.query_id is None
    more = JobKey.parse(f"fbspec:{SID}:3:1")
    assert more.speculative and more.move is None and more.seq == 3
    clip = JobKey.parse(f"pref:{QID}:1")
    assert (clip.query_id, clip.position, clip.session_id, clip.seq) == (QID, 1, None, None)
    init = JobKey.parse(f"init:preference:{SID}")
    assert init.stream == QueryKind.PREFERENCE and init.session_id == SID
    answer = JobKey.parse("answer:a:b:c")
    assert answer.answer_id == "a:b:c" and answer.session_id is None


def test_speculative_and_lead() -> None:
    """The claim order's inputs: speculative render-ahead work, and how far ahead of its
    participant a job's query is."""
    p = JobKey.parse
    assert p("fb:s:3").speculative and p("fbspec:s:3:1").speculative
    assert not p("fb:s:3:2").speculative and not p("pref:q:0").speculative
    assert p("fb:s:5:1").lead(3, {}) == 2 and p("fbspec:s:3:1").lead(3, {}) == 0
    assert p("pref:q1:0").lead(2, {"q1": 3}) == 1 and p("pref:q2:0").lead(2, {}) is None
    assert p("answer:x").lead(0, {}) is None


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "fb",
        "fb:",
        "fb:s",
        "fb:s:x",
        "fb:s:1:2:3",
        "fb::1",
        "fb:s:01",
        "fb:s:-1",
        "fb:s:+1",
        "fb:s: 1",
        "fbspec:s:1",
        "pref:q",
        "pref:q:1:2",
        "init:feedback",
        "init:both:s",
        "init:feedback:s:x",
        "answer:",
        "probe:1",
    ],
)
def test_bad_keys_are_refused_by_name(bad: str) -> None:
    with pytest.raises(ValueError, match="not a job key") as err:
        JobKey.parse(bad)
    assert repr(bad) in str(err.value)


def test_constructors_refuse_what_no_key_can_hold() -> None:
    with pytest.raises(ValueError):
        JobKey.feedback_ahead("a:b", 1)
    with pytest.raises(ValueError):
        JobKey.feedback_branch(SID, -1, 0)
    with pytest.raises(ValueError):
        JobKey.preference_clip("", 0)
    with pytest.raises(ValueError):
        JobKey.answer("")
