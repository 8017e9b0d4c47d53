"""The feedback clip: one planner step of π_abstract, executed by π_actual and filmed.

`film_planner_step` is the one definition of a feedback clip; the server's render
workers and the benchmarks call it. The step itself is `AbstractEnv.step` (the same
code Fig 4a runs); the camera attaches through its `on_tick` hook.
"""

from __future__ import annotations

from dataclasses import dataclass

from core.clips.filming import StepCamera
from core.planner.abstract_env import AbstractEnv, AbstractStep
from core.planner.grid import Cell, GridSpec, Move
from core.render.camera import CameraLike
from core.render.decor import GridDecor
from core.render.filmer import Filmer, FinishedClip

WALL_BUMP_S = 0.5
"""A wall bump runs no ticks; its clip holds the still arm for half a second."""
HOLD_S = 0.3
"""A step's clip holds its last frame this long, so the arrival reads before it stops."""


def wiped_cells(spec: GridSpec, mask: int) -> list[Cell]:
    """The cells set in a wiped-cells bitmask."""
    return [
        (r, c) for r in range(spec.rows) for c in range(spec.cols) if mask >> spec.index(r, c) & 1
    ]


@dataclass(frozen=True)
class FilmedStep:
    step: AbstractStep
    clip: FinishedClip
    before_cell: Cell
    before_wiped: list[Cell]


def film_planner_step(
    aenv: AbstractEnv,
    move: Move | int,
    renderer: Filmer,
    *,
    camera: CameraLike | None = None,
) -> FilmedStep:
    """Run planner step `move` from `aenv`'s current state and film it.

    The grid shows the wiped cells tinted, the current cell outlined and the target
    cell marked; the clip starts with the state before the step and ends holding the
    state after it.
    """
    move = Move(move)
    spec, world = aenv.spec, aenv.world
    before_cell = world.cell
    before_wiped = wiped_cells(spec, world.wiped)
    decor = GridDecor(spec, frozenset(before_wiped), before_cell, world.target(move))
    with renderer.writer() as writer:
        cam = StepCamera(renderer, writer, decor, spec, camera)
        cam.film(aenv.env)
        step = aenv.step(move, on_tick=cam)
        if step.ticks == 0:  # a wall bump: nothing moves
            cam.hold(max(1, round(WALL_BUMP_S * renderer.fps)) - 1)
        else:
            cam.hold(round(HOLD_S * renderer.fps))
        clip = writer.finish()
    return FilmedStep(step, clip, before_cell, before_wiped)
