"""Krippendorff's α (nominal) against hand-worked examples, and the ε interval."""

from __future__ import annotations

import math

import pytest

from server.services.reliability import beta_interval, krippendorff_alpha


def test_alpha_hand_worked() -> None:
    # Units [a, a], [a, b], [b, b]: the coincidences are o_aa = 2, o_ab = o_ba = 1,
    # o_bb = 2, so n_a = n_b = 3, n = 6; D_o ∝ o_ab + o_ba = 2 and D_e ∝ 2 n_a n_b /
    # (n - 1) = 18 / 5: α = 1 - 2 / (18 / 5) = 4 / 9.
    assert krippendorff_alpha([["a", "a"], ["a", "b"], ["b", "b"]]) == pytest.approx(4 / 9)


def test_alpha_hand_worked_three_coders_with_a_lone_value() -> None:
    # [1, 1, 2] gives o_11 = 1, o_12 = o_21 = 1 (pairs over m - 1 = 2); [2, 2] gives
    # o_22 = 2; [3] is not pairable. n_1 = 2, n_2 = 3, n = 5: D_o ∝ 2, D_e ∝ 2·2·3 / 4
    # = 3, α = 1 - 2 / 3.
    assert krippendorff_alpha([[1, 1, 2], [2, 2], [3]]) == pytest.approx(1 / 3)


def test_alpha_extremes() -> None:
    assert krippendorff_alpha([["x", "x"], ["y", "y"], ["x", "x", "x"]]) == pytest.approx(1.0)
    opposed = krippendorff_alpha([["x", "y"], ["y", "x"]])
    assert opposed is not None and opposed < 0  # systematic disagreement
    assert krippendorff_alpha([["x", "x"], ["x", "x"]]) is None  # no variation to expect
    assert krippendorff_alpha([["x"], []]) is None


def test_beta_interval_matches_known_quantiles() -> None:
    lo, hi = beta_interval(1.0, 1.0)  # uniform: the 2.5 % and 97.5 % points
    assert lo == pytest.approx(0.025, abs=1e-3) and hi == pytest.approx(0.975, abs=1e-3)
    lo, hi = beta_interval(1.0, 20.0)  # CDF 1 - (1 - x)^20
    assert lo == pytest.approx(1 - 0.975 ** (1 / 20), abs=1e-3)
    assert hi == pytest.approx(1 - 0.025 ** (1 / 20), abs=1e-3)
    lo, hi = beta_interval(9.5, 21.5)
    assert lo < 9.5 / 31 < hi and math.isfinite(lo)
