"""GridSpec validation and mapping, GridWorld transitions, resync and state features."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from core.planner.grid import (
    WIPE_REGION_X,
    WIPE_REGION_Y,
    GridSpec,
    GridWorld,
    Move,
)


@pytest.mark.parametrize(("rows", "cols", "name"), [(1, 4, "rows"), (4, 1, "cols"), (0, 0, "rows")])
def test_too_few_cells_names_the_parameter_and_range(rows: int, cols: int, name: str) -> None:
    with pytest.raises(ValueError, match=rf"{name}=.*2\.\.12"):
        GridSpec.for_desk(rows, cols)


@pytest.mark.parametrize(("rows", "cols"), [(13, 13), (4, 13)])
def test_more_than_12_per_side_is_beyond_the_desk(rows: int, cols: int) -> None:
    with pytest.raises(ValueError, match="beyond the desk's reach/resolution"):
        GridSpec.for_desk(rows, cols)


def test_cells_finer_than_the_minimum_are_beyond_the_desk() -> None:
    with pytest.raises(ValueError, match="beyond the desk's reach/resolution"):
        GridSpec.for_desk(10, 4)  # 0.32 m / 10 rows = 0.032 m
    with pytest.raises(ValueError, match="beyond the desk's reach/resolution"):
        GridSpec(4, 4, WIPE_REGION_X, (0.0, 0.1))  # 0.025 m columns


def test_4x4_is_ok_and_uses_the_wipe_region() -> None:
    spec = GridSpec.for_desk(4, 4)
    assert (spec.x_range, spec.y_range) == (WIPE_REGION_X, WIPE_REGION_Y)
    assert spec.n_cells == 16


def test_reversed_range_is_rejected() -> None:
    with pytest.raises(ValueError, match="x_range"):
        GridSpec(4, 4, (0.6, 0.3), WIPE_REGION_Y)


@given(rows=st.integers(2, 8), cols=st.integers(2, 12))
def test_cell_mapping_round_trips(rows: int, cols: int) -> None:
    spec = GridSpec.for_desk(rows, cols)
    for r in range(rows):
        for c in range(cols):
            assert spec.cell_of(*spec.cell_center(r, c)) == (r, c)


def test_cell_of_clamps_to_the_grid() -> None:
    spec = GridSpec.for_desk(4, 4)
    assert spec.cell_of(-5.0, -5.0) == (0, 0)
    assert spec.cell_of(5.0, 5.0) == (3, 3)
    assert spec.cell_of(WIPE_REGION_X[1], WIPE_REGION_Y[1]) == (3, 3)


def test_rows_grow_along_x_and_cols_along_y() -> None:
    spec = GridSpec.for_desk(4, 4)
    x0, y0 = spec.cell_center(0, 0)
    assert (x0, y0) == pytest.approx((0.34, -0.1875))
    world = GridWorld(spec)
    world.step(Move.UP)
    assert world.cell == (1, 0) and spec.cell_center(1, 0)[0] > x0
    world.step(Move.LEFT)
    assert world.cell == (1, 1) and spec.cell_center(1, 1)[1] > y0


def test_wall_bump_keeps_the_cell_and_flags_it() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    tr = world.step(Move.DOWN)
    assert tr.wall_bump and not tr.revisit and not tr.entered_unwiped
    assert tr.cell == world.cell == (0, 0)
    assert world.metrics().wall_bumps == 1 and world.steps == 1


def test_revisit_is_flagged() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    assert world.step(Move.UP).entered_unwiped
    tr = world.step(Move.DOWN)
    assert tr.revisit and not tr.entered_unwiped and world.metrics().revisits == 1


def test_resync_sets_the_true_cell_and_marks_it_wiped() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    tr = world.resync((2, 3))
    assert world.cell == tr.cell == (2, 3) and tr.resynced and tr.entered_unwiped
    assert world.is_wiped(2, 3) and world.n_wiped == 2 and world.steps == 1
    with pytest.raises(ValueError):
        world.resync((4, 0))


def test_state_index_is_cell_times_16_plus_neighbour_mask() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4))
    walls_down_right = (1 << Move.DOWN) | (1 << Move.RIGHT)
    assert world.state_index() == 0 * 16 + walls_down_right
    world.step(Move.UP)  # (1, 0): (0, 0) below is wiped, right is a wall
    assert world.state_index() == 4 * 16 + walls_down_right
    assert world.n_states == 16 * 16


def test_done_when_all_wiped() -> None:
    world = GridWorld(GridSpec.for_desk(2, 2))
    for move in (Move.UP, Move.LEFT):
        assert not world.step(move).done
    tr = world.step(Move.DOWN)
    assert tr.done and world.metrics().coverage == 1.0 and world.metrics().steps == 3


def test_done_at_max_steps_and_no_step_after() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4), max_steps=2)
    world.step(Move.DOWN)
    assert world.step(Move.DOWN).done
    with pytest.raises(RuntimeError):
        world.step(Move.UP)
    assert GridWorld(GridSpec.for_desk(4, 4)).max_steps == 48


def test_start_cell_is_configurable_and_wiped() -> None:
    world = GridWorld(GridSpec.for_desk(4, 4), start=(2, 3))
    assert world.cell == (2, 3) and world.is_wiped(2, 3)
    world.reset(start=(1, 1))
    assert world.cell == (1, 1) and world.n_wiped == 1 and world.steps == 0
    with pytest.raises(ValueError):
        GridWorld(GridSpec.for_desk(4, 4), start=(4, 4))
