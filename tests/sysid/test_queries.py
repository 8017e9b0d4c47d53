"""Query selection (core.sysid.queries): the answer model, information gain, the ε fit."""

from __future__ import annotations

import numpy as np
import pytest

from core.humans.base import PreferenceAnswer, QueryTruth
from core.humans.preference import ClosestCandidateTeacher
from core.sysid.config import FinetuneConfig
from core.sysid.queries import (
    AnswerModel,
    AnswerModelFit,
    closest_fraction,
    expected_information_gain,
    infogain_query,
    outcome_likelihoods,
    select_query,
)

VALUES = np.round(np.linspace(0.76, 0.86, 11), 3)


def test_closest_fraction_splits_cells_at_the_midpoint() -> None:
    f = closest_fraction(VALUES, [3, 5])
    assert f.shape == (11, 2)
    np.testing.assert_allclose(f.sum(axis=1), 1.0)
    assert (f[:4, 0] == 1.0).all() and (f[5:, 1] == 1.0).all()
    np.testing.assert_allclose(f[4], [0.5, 0.5])  # candidate 4 sits on the midpoint
    # adjacent pair: the boundary falls between cells, no cell is split
    g = closest_fraction(VALUES, [3, 4])
    assert set(np.unique(g)) == {0.0, 1.0}


def test_outcome_likelihoods_rows_are_distributions() -> None:
    model = AnswerModel(eps=0.2, tie=0.05, cant_tell=0.1)
    for shown in ([0, 10], [2, 3], [1, 5, 9]):
        lik = outcome_likelihoods(VALUES, shown, model)
        assert lik.shape == (11, len(shown) + 2)
        np.testing.assert_allclose(lik.sum(axis=1), 1.0)
        np.testing.assert_allclose(lik[:, -2], 0.05)
        np.testing.assert_allclose(lik[:, -1], 0.1)
    lik = outcome_likelihoods(VALUES, [2, 3], AnswerModel(eps=0.25))
    np.testing.assert_allclose(lik[0, :2], [0.75, 0.25])


def test_information_gain_is_the_answers_entropy_for_a_perfect_teacher() -> None:
    b = np.full(11, 1 / 11)
    # pair (4, 5) splits the cells 5 | 6: a deterministic answer, EIG = H(5/11, 6/11)
    q = 5 / 11
    h = -(q * np.log(q) + (1 - q) * np.log(1 - q))
    assert expected_information_gain(b, VALUES, [4, 5], AnswerModel(eps=0.0)) == pytest.approx(h)
    # a certain answer carries nothing; mistakes lower the gain
    peaked = np.zeros(11)
    peaked[2] = 1.0
    assert expected_information_gain(peaked, VALUES, [7, 9], AnswerModel(0.0)) == pytest.approx(0)
    assert expected_information_gain(b, VALUES, [4, 5], AnswerModel(eps=0.25)) < h


def test_infogain_asks_about_the_uncertain_boundary() -> None:
    b = np.zeros(11)
    b[6], b[7] = 0.5, 0.5
    # the informative pairs split 6 from 7 (midpoint 6.5); the most mass shown is (6, 7)
    assert infogain_query(b, VALUES, 2, AnswerModel(eps=0.1)) == [6, 7]
    b3 = np.zeros(11)
    b3[[2, 5, 8]] = 1 / 3
    triple = infogain_query(b3, VALUES, 3, AnswerModel(eps=0.1))
    assert triple == [2, 5, 8]  # each hypothesis gets its own answer


def test_infogain_never_asks_a_pair_with_a_near_certain_answer() -> None:
    rng = np.random.default_rng(0)
    b = np.exp(-0.5 * ((np.arange(11) - 3.3) / 0.8) ** 2)
    b /= b.sum()
    model = AnswerModel(eps=0.1)
    chosen = infogain_query(b, VALUES, 2, model)
    gains = [
        expected_information_gain(b, VALUES, list(rng.choice(11, 2, replace=False)), model)
        for _ in range(200)
    ]
    assert expected_information_gain(b, VALUES, chosen, model) >= max(gains) - 1e-12
    assert expected_information_gain(b, VALUES, chosen, model) > 2 * np.mean(gains)


def test_greedy_search_for_large_tuples(monkeypatch: pytest.MonkeyPatch) -> None:
    import core.sysid.queries as queries

    monkeypatch.setattr(queries, "EXHAUSTIVE_MAX", 1)
    b = np.full(11, 1 / 11)
    chosen = infogain_query(b, VALUES, 4, AnswerModel(eps=0.1))
    assert len(set(chosen)) == 4 and chosen == sorted(chosen)


def test_select_query_keeps_the_old_draws_and_shuffles_infogain() -> None:
    b = np.linspace(1, 2, 11)
    b /= b.sum()
    for sampling in ("uniform", "belief"):
        a = select_query(b, VALUES, 2, sampling, np.random.default_rng(5))
        r = np.random.default_rng(5)
        if sampling == "uniform":
            ref = [int(i) for i in r.choice(11, size=2, replace=False)]
        else:
            p = b + 1e-6
            ref = [int(i) for i in r.choice(11, size=2, replace=False, p=p / p.sum())]
        assert a == ref
    orders = {
        tuple(select_query(b, VALUES, 2, "infogain", np.random.default_rng(s))) for s in range(20)
    }
    assert len(orders) == 2 and len({frozenset(o) for o in orders}) == 1
    with pytest.raises(ValueError, match="sampling"):
        select_query(b, VALUES, 2, "volume", np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sampling"):
        FinetuneConfig(sampling="volume")  # type: ignore[arg-type]


@pytest.mark.parametrize("eps", [0.0, 0.25])
def test_fitted_mistake_rate_follows_the_teacher(eps: float) -> None:
    rng = np.random.default_rng(1)
    teacher = ClosestCandidateTeacher(eps)
    fit = AnswerModelFit()
    true_phi = 0.803
    b = np.zeros(11)
    b[4] = 1.0  # the belief holds the truth's cell
    for _ in range(300):
        shown = [int(i) for i in rng.choice(11, 2, replace=False)]
        truth = QueryTruth(tuple(float(VALUES[i]) for i in shown), true_phi)
        fit.update(b, VALUES, shown, teacher.prefer([], rng, truth))
    assert fit.model().eps == pytest.approx(eps, abs=0.05)


def test_ties_and_cant_tell_are_counted_apart() -> None:
    fit = AnswerModelFit()
    b = np.full(11, 1 / 11)
    eps0 = fit.model().eps
    for _ in range(10):
        fit.update(b, VALUES, [0, 1], PreferenceAnswer.tie())
    for _ in range(30):
        fit.update(b, VALUES, [0, 1], PreferenceAnswer.cant_tell())
    m = fit.model()
    assert m.eps == eps0  # neither is a choice
    assert m.tie == pytest.approx(10.5 / 50) and m.cant_tell == pytest.approx(30.5 / 50)
    assert m.tie + m.cant_tell <= 1.0
