"""Hypothesis properties: what an answer body may be (and what the store makes of it),
and the preference losses (core/sysid/losses.py) beyond their hand-computed cases."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from core.sysid.losses import (
    cross_entropy_preference_loss,
    nway_preference_loss,
    soft_preference_loss,
)
from server.schemas import AnswerCreate, unstorable_char
from server.services.participation import AnswerRejected, _parse

ANY_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner),
    max_leaves=5,
)
GOOD_ID = st.from_regex(r"\A[A-Za-z0-9_.:-]{8,64}\Z")


@settings(max_examples=200)
@given(answer_id=GOOD_ID, feedback=ANY_JSON)
def test_feedback_accepted_iff_strict_int_in_minus1_0_1(answer_id: str, feedback: Any) -> None:
    body = {"answer_id": answer_id, "query_id": "q", "feedback": feedback}
    valid = type(feedback) is int and feedback in (-1, 0, 1)
    try:
        parsed = AnswerCreate.model_validate(body)
    except ValidationError:
        assert not valid
    else:
        assert valid and parsed.feedback == feedback


@settings(max_examples=200)
@given(answer_id=st.text(max_size=80))
def test_answer_id_shape(answer_id: str) -> None:
    import re

    ok = re.fullmatch(r"[A-Za-z0-9_.:-]{8,64}", answer_id) is not None
    body = {"answer_id": answer_id, "query_id": "q", "feedback": 0}
    try:
        AnswerCreate.model_validate(body)
    except ValidationError:
        assert not ok
    else:
        assert ok


@given(
    feedback=st.none() | st.sampled_from([-1, 0, 1]),
    kind=st.none() | st.sampled_from(["choice", "tie", "cant_tell", "other"]),
    clip=st.none() | st.text(min_size=1, max_size=8),
    extra=st.booleans(),
)
def test_exactly_one_of_feedback_or_preference(
    feedback: int | None, kind: str | None, clip: str | None, extra: bool
) -> None:
    body: dict[str, Any] = {"answer_id": "a" * 8, "query_id": "q"}
    if feedback is not None:
        body["feedback"] = feedback
    if kind is not None:
        body["preference"] = {"kind": kind, **({"clip_id": clip} if clip is not None else {})}
    if extra:
        body["surprise"] = 1
    # A clip id is an id: any text but control characters (NUL included).
    clip_ok = bool(clip) and unstorable_char(clip or "") is None
    pref_ok = (kind in ("tie", "cant_tell") and clip is None) or (kind == "choice" and clip_ok)
    valid = not extra and (
        (feedback is not None and kind is None) or (feedback is None and pref_ok)
    )
    try:
        AnswerCreate.model_validate(body)
    except ValidationError:
        assert not valid
    else:
        assert valid


@given(
    n=st.integers(2, 6),
    pick=st.integers(0, 10),
    foreign=st.booleans(),
    kind=st.sampled_from(["choice", "tie", "cant_tell"]),
)
def test_parse_maps_a_choice_to_its_clip_position(
    n: int, pick: int, foreign: bool, kind: str
) -> None:
    clips = [SimpleNamespace(id=f"clip{i}") for i in range(n)]
    q: Any = SimpleNamespace(id="q1", kind="preference", clips=clips)
    clip_id = "elsewhere" if foreign else clips[pick % n].id
    pref = {"kind": kind, "clip_id": clip_id} if kind == "choice" else {"kind": kind}
    body = AnswerCreate.model_validate({"answer_id": "a" * 8, "query_id": "q1", "preference": pref})
    if kind == "choice" and foreign:
        with pytest.raises(AnswerRejected) as err:
            _parse(q, body)
        assert err.value.status == 422
        return
    parsed = _parse(q, body)
    assert parsed.kind == kind
    assert parsed.choice == (pick % n if kind == "choice" else None)
    fb = AnswerCreate.model_validate({"answer_id": "a" * 8, "query_id": "q1", "feedback": 1})
    with pytest.raises(AnswerRejected):  # a feedback answer to a preference query
        _parse(q, fb)


# -- losses -----------------------------------------------------------------------------------


@st.composite
def logits_and_pair(draw: Any) -> tuple[torch.Tensor, int, int]:
    k = draw(st.integers(2, 8))
    z = draw(st.lists(st.floats(-6, 6), min_size=k, max_size=k))
    i, j = draw(st.lists(st.integers(0, k - 1), min_size=2, max_size=2, unique=True))
    return torch.tensor([z], dtype=torch.float64), i, j


@given(lp=logits_and_pair(), p=st.floats(0.13, 1.0))
def test_eq2_step_moves_towards_the_preferred(lp: tuple[torch.Tensor, int, int], p: float) -> None:
    """d/dz (z_pref - z_rej) of Eq 2 is -(D_p - D_r)(1 - D_p - D_r) - 2p < 0 once p > 1/8:
    gradient descent always raises the preferred candidate against the rejected one."""
    z, i, j = lp
    z.requires_grad_(True)
    loss = soft_preference_loss(torch.softmax(z, 1), torch.tensor([i]), torch.tensor([j]), p=p)
    loss.backward()
    assert z.grad is not None
    assert float(z.grad[0, i] - z.grad[0, j]) < 0


@given(lp=logits_and_pair())
def test_ce_step_raises_the_preferred_above_every_other(lp: tuple[torch.Tensor, int, int]) -> None:
    z, i, _ = lp
    z.requires_grad_(True)
    cross_entropy_preference_loss(torch.softmax(z, 1), torch.tensor([i])).backward()
    assert z.grad is not None
    g = z.grad[0]
    assert all(float(g[i]) <= float(g[m]) for m in range(len(g)))


@given(data=st.data(), k=st.integers(3, 8), p=st.floats(0.0, 1.0))
def test_eq3_ignores_the_order_clips_are_shown_in(data: Any, k: int, p: float) -> None:
    n = data.draw(st.integers(2, k))
    z = torch.tensor([data.draw(st.lists(st.floats(-5, 5), min_size=k, max_size=k))])
    dist = torch.softmax(z.double(), 1)
    shown = data.draw(st.lists(st.integers(0, k - 1), min_size=n, max_size=n, unique=True))
    chosen = data.draw(st.integers(0, n - 1))
    perm = data.draw(st.permutations(list(range(n))))
    a = nway_preference_loss(dist, torch.tensor([shown]), torch.tensor([chosen]), p)
    shown2 = [shown[m] for m in perm]
    b = nway_preference_loss(dist, torch.tensor([shown2]), torch.tensor([perm.index(chosen)]), p)
    assert torch.allclose(a, b)
    twice = nway_preference_loss(
        dist.repeat(2, 1),
        torch.tensor([shown, shown2]),
        torch.tensor([chosen, perm.index(chosen)]),
        p,
    )
    assert torch.allclose(a, twice)  # a batch is a mean: repeating a row changes nothing
