import math
import re

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from core.sysid.losses import (
    LOG_FLOOR,
    cross_entropy_preference_loss,
    nway_preference_loss,
    soft_preference_loss,
)

D = torch.tensor([[0.5, 0.3, 0.2]], dtype=torch.float64)


def idx(*values: int) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.long)


def test_eq2_matches_hand_computation() -> None:
    # preferred φ_0, rejected φ_1, p = 0.25: w = (0.5 + 0.25, 0.3 - 0.25)
    expected = -((0.5 + 0.25) * math.log(0.5) + (0.3 - 0.25) * math.log(0.3))
    assert float(soft_preference_loss(D, idx(0), idx(1), p=0.25)) == pytest.approx(expected)


def test_eq3_matches_hand_computation() -> None:
    # all three shown, the third chosen: y = (-1/2, -1/2, 1)
    w = (0.5 - 0.125, 0.3 - 0.125, 0.2 + 0.25)
    expected = -sum(wi * math.log(di) for wi, di in zip(w, (0.5, 0.3, 0.2), strict=True))
    got = nway_preference_loss(D, torch.tensor([[0, 1, 2]]), idx(2), p=0.25)
    assert float(got) == pytest.approx(expected)


def test_ce_matches_hand_computation() -> None:
    assert float(cross_entropy_preference_loss(D, idx(2))) == pytest.approx(-math.log(0.2))


def test_batch_is_averaged() -> None:
    dist = torch.cat([D, D.flip(1)])
    single = [float(cross_entropy_preference_loss(d.unsqueeze(0), idx(0))) for d in dist]
    assert float(cross_entropy_preference_loss(dist, idx(0, 0))) == pytest.approx(sum(single) / 2)


@pytest.mark.parametrize("which", ["soft", "ce"])
def test_one_sgd_step_raises_preferred_and_lowers_rejected(which: str) -> None:
    logits = D.log().clone().requires_grad_(True)
    dist = torch.softmax(logits, dim=1)
    if which == "soft":
        loss = soft_preference_loss(dist, idx(0), idx(1))
    else:
        loss = cross_entropy_preference_loss(dist, idx(0))
    loss.backward()
    assert logits.grad is not None
    with torch.no_grad():
        after = torch.softmax(logits - 0.1 * logits.grad, dim=1)
    assert after[0, 0] > D[0, 0] and after[0, 1] < D[0, 1]


def test_log_is_clamped_for_a_collapsed_candidate() -> None:
    dist = torch.tensor([[1.0, 0.0]])
    loss = soft_preference_loss(dist, idx(1), idx(0))
    assert math.isfinite(float(loss))
    assert float(loss) == pytest.approx(-0.25 * math.log(LOG_FLOOR), rel=1e-4)


@st.composite
def preference_batches(
    draw: st.DrawFn, min_n: int = 2
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    k = draw(st.integers(min_n, 8))
    n = draw(st.integers(min_n, k))
    b = draw(st.integers(1, 4))
    logits = draw(
        st.lists(st.floats(-30, 30), min_size=b * k, max_size=b * k).map(
            lambda v: torch.tensor(v, dtype=torch.float64).reshape(b, k)
        )
    )
    rows = [draw(st.permutations(range(k)))[:n] for _ in range(b)]
    chosen = draw(st.lists(st.integers(0, n - 1), min_size=b, max_size=b))
    p = draw(st.floats(0.0, 1.0))
    return torch.softmax(logits, dim=1), torch.tensor(rows), torch.tensor(chosen), p


@settings(max_examples=60, deadline=None)
@given(preference_batches())
def test_losses_are_finite_and_above_their_documented_bound(
    batch: tuple[torch.Tensor, torch.Tensor, torch.Tensor, float],
) -> None:
    dist, shown, chosen, p = batch
    bound = -p * math.log(1 / LOG_FLOOR) - 1e-9  # see the losses module docstring
    eq3 = float(nway_preference_loss(dist, shown, chosen, p))
    preferred = shown.gather(1, chosen.unsqueeze(1)).squeeze(1)
    ce = float(cross_entropy_preference_loss(dist, preferred))
    assert math.isfinite(eq3) and eq3 >= bound
    assert math.isfinite(ce) and ce >= 0.0


@settings(max_examples=60, deadline=None)
@given(preference_batches())
def test_eq3_with_two_clips_is_eq2(
    batch: tuple[torch.Tensor, torch.Tensor, torch.Tensor, float],
) -> None:
    dist, shown, chosen, p = batch
    pair = shown[:, :2]
    chosen = chosen.clamp(max=1)
    preferred = pair.gather(1, chosen.unsqueeze(1)).squeeze(1)
    rejected = pair.gather(1, (1 - chosen).unsqueeze(1)).squeeze(1)
    eq2 = soft_preference_loss(dist, preferred, rejected, p)
    eq3 = nway_preference_loss(dist, pair, chosen, p)
    assert float(eq3) == pytest.approx(float(eq2), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("p", [-0.1, 1.5, float("nan")])
def test_p_outside_unit_interval_is_rejected(p: float) -> None:
    with pytest.raises(ValueError, match=re.escape(str(p))):
        soft_preference_loss(D, idx(0), idx(1), p=p)
    with pytest.raises(ValueError, match=re.escape(str(p))):
        nway_preference_loss(D, torch.tensor([[0, 1]]), idx(0), p=p)


def test_fewer_than_two_shown_is_rejected() -> None:
    with pytest.raises(ValueError, match="N=1"):
        nway_preference_loss(D, torch.tensor([[0]]), idx(0))


def test_preferred_equal_to_rejected_is_rejected() -> None:
    with pytest.raises(ValueError, match=re.escape("preferred=[1] rejected=[1]")):
        soft_preference_loss(D, idx(1), idx(1))


def test_chosen_outside_shown_is_rejected() -> None:
    with pytest.raises(ValueError, match=re.escape("chosen indices must be in [0, 2), got [2]")):
        nway_preference_loss(D, torch.tensor([[0, 1]]), idx(2))
    with pytest.raises(ValueError, match=re.escape("got [-1]")):
        nway_preference_loss(D, torch.tensor([[0, 1]]), idx(-1))


def test_index_out_of_candidates_and_duplicates_are_rejected() -> None:
    with pytest.raises(ValueError, match=re.escape("preferred indices must be in [0, 3), got [3]")):
        cross_entropy_preference_loss(D, idx(3))
    with pytest.raises(ValueError, match=re.escape("distinct per row, got [[1, 1]]")):
        nway_preference_loss(D, torch.tensor([[1, 1]]), idx(0))
    with pytest.raises(ValueError, match="integer tensor"):
        cross_entropy_preference_loss(D, torch.tensor([0.0]))


def test_bad_distributions_are_rejected_naming_the_shape() -> None:
    with pytest.raises(ValueError, match=re.escape("(3,)")):
        cross_entropy_preference_loss(D[0], idx(0))
    with pytest.raises(ValueError, match=re.escape("shape (1, 3)")):
        cross_entropy_preference_loss(D * 2, idx(0))
    with pytest.raises(ValueError, match=re.escape("(2,)")):
        soft_preference_loss(D, idx(0, 1), idx(1, 2))
