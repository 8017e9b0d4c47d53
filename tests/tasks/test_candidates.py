import numpy as np
import pytest

from core.tasks.candidates import CandidateSet, cube_masses, desk_heights


def test_factories_match_the_paper_grids() -> None:
    heights, masses = desk_heights(), cube_masses()
    assert len(heights) == 11 and heights.values[0] == 0.76 and heights.values[-1] == 0.86
    assert len(masses) == 10 and masses.values[0] == 0.1 and masses.values[-1] == 1.0
    assert (heights.name, heights.units, masses.name, masses.units) == (
        "desk_height",
        "m",
        "cube_mass",
        "kg",
    )
    assert heights.index_of(0.81) == 5 and masses.index_of(0.3) == 2


def test_index_of_rejects_a_near_miss_naming_value_and_set() -> None:
    with pytest.raises(ValueError, match=r"0\.815 m is not a candidate of .*desk_height"):
        desk_heights().index_of(0.815)


def test_mean_is_the_expectation_and_checks_shape() -> None:
    phis = desk_heights()
    uniform = np.full(len(phis), 1 / len(phis))
    assert phis.mean(uniform) == pytest.approx(0.81)
    assert phis.mean(np.eye(len(phis))[3]) == pytest.approx(0.79)
    with pytest.raises(ValueError, match=r"\(10,\).*\(11,\)"):
        phis.mean(np.ones(10) / 10)


def test_mode_is_the_most_probable_candidate_and_checks_shape() -> None:
    phis = desk_heights()
    d = np.full(len(phis), 0.05)
    d[7] = 0.5
    assert phis.mode(d) == pytest.approx(0.83)
    with pytest.raises(ValueError, match=r"\(10,\).*\(11,\)"):
        phis.mode(np.ones(10) / 10)


def test_cells_split_the_range_at_midpoints() -> None:
    phis = desk_heights()
    assert phis.cell(0.76) == pytest.approx((0.76, 0.765))
    assert phis.cell(0.81) == pytest.approx((0.805, 0.815))
    assert phis.cell(0.86) == pytest.approx((0.855, 0.86))
    with pytest.raises(ValueError, match="not a candidate"):
        phis.cell(0.812)


def test_values_are_validated_and_read_only() -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        CandidateSet(np.array([0.2, 0.1]), name="x", units="m")
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        CandidateSet(np.array([0.2]), name="x", units="m")
    with pytest.raises(ValueError, match="read-only"):
        desk_heights().values[0] = 1.0
