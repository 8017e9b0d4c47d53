"""The abstract wiping problem (paper §5.2): a grid over the desk and its MDP.

Axes (a top-down view, robot base at the bottom of the page, world z towards
the viewer): the row index r grows along +x (away from the base) and the
column index c grows along +y (to the robot's left). Cell (0, 0) is the
nearest, rightmost cell, at (x_range[0], y_range[0]) + half a cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

# The part of the desk the UR5e reaches comfortably with the sponge, in
# world metres; the sim engineer may retune these to the scene.
WIPE_REGION_X: tuple[float, float] = (0.30, 0.62)
WIPE_REGION_Y: tuple[float, float] = (-0.25, 0.25)

MIN_CELLS_PER_SIDE = 2
MAX_CELLS_PER_SIDE = 12
# Below this a goal cell is finer than the arm's tracking error and the sponge.
MIN_CELL_SIZE = 0.04

Cell = tuple[int, int]


class Move(IntEnum):
    """High-level actions a of π_abstract; the goal g is the neighbouring cell.

    UP/DOWN move along ±x (row ±1), LEFT/RIGHT along ±y (column ±1), as seen
    from above with the robot at the bottom of the view.
    """

    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3

    @property
    def delta(self) -> Cell:
        """(Δrow, Δcol) of this move."""
        return _DELTAS[self]


_DELTAS: dict[Move, Cell] = {
    Move.UP: (1, 0),
    Move.DOWN: (-1, 0),
    Move.LEFT: (0, 1),
    Move.RIGHT: (0, -1),
}


def _check_count(name: str, n: int) -> None:
    if isinstance(n, bool) or not isinstance(n, int):
        raise ValueError(f"{name} must be an int in {MIN_CELLS_PER_SIDE}..{MAX_CELLS_PER_SIDE}")
    if n < MIN_CELLS_PER_SIDE:
        raise ValueError(
            f"{name}={n}: must be in {MIN_CELLS_PER_SIDE}..{MAX_CELLS_PER_SIDE} "
            "(a 1-wide grid has no route to learn)"
        )
    if n > MAX_CELLS_PER_SIDE:
        raise ValueError(
            f"{name}={n} is beyond the desk's reach/resolution "
            f"(at most {MAX_CELLS_PER_SIDE} cells per side)"
        )


@dataclass(frozen=True)
class GridSpec:
    """R x C cells mapped linearly onto a desk rectangle (the paper's linear transform)."""

    rows: int
    cols: int
    x_range: tuple[float, float] = WIPE_REGION_X
    y_range: tuple[float, float] = WIPE_REGION_Y

    def __post_init__(self) -> None:
        _check_count("rows", self.rows)
        _check_count("cols", self.cols)
        for name, (lo, hi) in (("x_range", self.x_range), ("y_range", self.y_range)):
            if not lo < hi:
                raise ValueError(f"{name}={(lo, hi)} must be (low, high) with low < high")
        for axis, size in (("x", self.cell_size_x), ("y", self.cell_size_y)):
            if size < MIN_CELL_SIZE:
                raise ValueError(
                    f"{self.rows}x{self.cols} cells are {size:.3f} m along {axis}: beyond the "
                    f"desk's reach/resolution (cells must be at least {MIN_CELL_SIZE} m)"
                )

    @classmethod
    def for_desk(
        cls,
        rows: int,
        cols: int,
        reach_x: tuple[float, float] = WIPE_REGION_X,
        reach_y: tuple[float, float] = WIPE_REGION_Y,
    ) -> GridSpec:
        """A grid over the region of the desk the arm can wipe."""
        return cls(rows, cols, reach_x, reach_y)

    @property
    def n_cells(self) -> int:
        return self.rows * self.cols

    @property
    def cell_size_x(self) -> float:
        return (self.x_range[1] - self.x_range[0]) / self.rows

    @property
    def cell_size_y(self) -> float:
        return (self.y_range[1] - self.y_range[0]) / self.cols

    def contains(self, r: int, c: int) -> bool:
        return 0 <= r < self.rows and 0 <= c < self.cols

    def index(self, r: int, c: int) -> int:
        """Flat cell index r*cols + c."""
        return r * self.cols + c

    def cell_center(self, r: int, c: int) -> tuple[float, float]:
        """Desk (x, y) of the centre of cell (r, c): the goal g handed to π_actual."""
        if not self.contains(r, c):
            raise ValueError(f"cell {(r, c)} is outside the {self.rows}x{self.cols} grid")
        x = self.x_range[0] + (r + 0.5) * self.cell_size_x
        y = self.y_range[0] + (c + 0.5) * self.cell_size_y
        return x, y

    def cell_of(self, x: float, y: float) -> Cell:
        """The cell under desk point (x, y), clamped to the grid (for resync after a miss)."""
        r = int((x - self.x_range[0]) // self.cell_size_x)
        c = int((y - self.y_range[0]) // self.cell_size_y)
        return min(max(r, 0), self.rows - 1), min(max(c, 0), self.cols - 1)


# Neighbour-mask bits follow Move order: bit m is set when the neighbour in
# direction m is already wiped or is a wall.
N_NEIGHBOUR_MASKS = 1 << len(Move)


@dataclass(frozen=True)
class GridTransition:
    """What one high-level step did; a simulated teacher judges from these flags."""

    cell: Cell
    entered_unwiped: bool
    revisit: bool
    wall_bump: bool
    done: bool
    resynced: bool = False


@dataclass(frozen=True)
class EpisodeMetrics:
    """Per-episode performance; coverage is the paper's Fig 4a measure."""

    coverage: float
    revisits: int
    wall_bumps: int
    steps: int


class GridWorld:
    """The abstract MDP M_abstract: where the sponge is and which cells are wiped.

    The state seen by π_abstract is the current cell plus a 4-bit mask of
    which neighbours are wiped or walls (`state_index`). Per-cell preferences
    alone cannot learn coverage: the right move out of a cell depends on
    which neighbours are already done, and the mask is the smallest feature
    that tells a tabular softmax that.

    Hierarchical use, one high-level step::

        goal = world.target(move)              # g for π_actual
        ...run π_actual to spec.cell_center(*goal)...
        actual = spec.cell_of(x, y)
        tr = world.step(move) if actual == goal else world.resync(actual)
    """

    def __init__(self, spec: GridSpec, start: Cell = (0, 0), max_steps: int | None = None) -> None:
        if not spec.contains(*start):
            raise ValueError(f"start {start} is outside the {spec.rows}x{spec.cols} grid")
        self.spec = spec
        self.start = start
        self.max_steps = 3 * spec.n_cells if max_steps is None else max_steps
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        self.reset()

    @property
    def n_states(self) -> int:
        return self.spec.n_cells * N_NEIGHBOUR_MASKS

    def reset(self, start: Cell | None = None) -> int:
        """Start an episode with the sponge on `start` (wiped); returns the state index."""
        cell = self.start if start is None else start
        if not self.spec.contains(*cell):
            raise ValueError(f"start {cell} is outside the {self.spec.rows}x{self.spec.cols} grid")
        self.cell: Cell = cell
        self.wiped = 0  # bitmask over flat cell indices
        self.steps = 0
        self.revisits = 0
        self.wall_bumps = 0
        self._mark(cell)
        return self.state_index()

    def is_wiped(self, r: int, c: int) -> bool:
        return bool(self.wiped >> self.spec.index(r, c) & 1)

    @property
    def n_wiped(self) -> int:
        return self.wiped.bit_count()

    @property
    def done(self) -> bool:
        return self.n_wiped == self.spec.n_cells or self.steps >= self.max_steps

    def target(self, move: Move) -> Cell:
        """The cell `move` leads to (the current one at a wall); changes nothing."""
        dr, dc = Move(move).delta
        r, c = self.cell[0] + dr, self.cell[1] + dc
        return (r, c) if self.spec.contains(r, c) else self.cell

    def neighbour_mask(self) -> int:
        """Bit m set when the neighbour in direction Move(m) is wiped or a wall."""
        mask = 0
        for move in Move:
            dr, dc = move.delta
            r, c = self.cell[0] + dr, self.cell[1] + dc
            if not self.spec.contains(r, c) or self.is_wiped(r, c):
                mask |= 1 << move
        return mask

    def state_index(self) -> int:
        """Tabular state s = cell_index * 16 + neighbour_mask."""
        return self.spec.index(*self.cell) * N_NEIGHBOUR_MASKS + self.neighbour_mask()

    def step(self, move: Move) -> GridTransition:
        """Move one cell; at a wall stay put and flag a wall bump."""
        if self.done:
            raise RuntimeError("episode is over: call reset()")
        goal = self.target(move)
        if goal == self.cell:
            self.steps += 1
            self.wall_bumps += 1
            return GridTransition(self.cell, False, False, True, self.done)
        return self._enter(goal, resynced=False)

    def resync(self, cell: Cell) -> GridTransition:
        """Use instead of `step` when π_actual missed: the sponge is really on `cell`.

        The grid may drift from the desk when the low-level policy fails its
        goal (paper §5.2); this puts the abstract state back under the sponge,
        marks that cell wiped and counts the step.
        """
        if not self.spec.contains(*cell):
            raise ValueError(f"cell {cell} is outside the {self.spec.rows}x{self.spec.cols} grid")
        return self._enter(cell, resynced=True)

    def metrics(self) -> EpisodeMetrics:
        return EpisodeMetrics(
            coverage=self.n_wiped / self.spec.n_cells,
            revisits=self.revisits,
            wall_bumps=self.wall_bumps,
            steps=self.steps,
        )

    def _enter(self, cell: Cell, resynced: bool) -> GridTransition:
        fresh = not self.is_wiped(*cell)
        self.cell = cell
        self._mark(cell)
        self.steps += 1
        self.revisits += not fresh
        return GridTransition(cell, fresh, not fresh, False, self.done, resynced)

    def _mark(self, cell: Cell) -> None:
        self.wiped |= 1 << self.spec.index(*cell)
