"""Task decorations drawn into an `mjvScene` after `update_scene`: grid cells, markers.

Nothing here touches the MjModel: the geoms are appended to the renderer's scene for
one frame only (MuJoCo's "user geoms"), so the simulation never sees them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from core.planner.grid import Cell, GridSpec
from core.render.overlay import Rgba

CELL_RGBA: Rgba = (1.0, 1.0, 1.0, 0.10)
"""Unwiped cells: a faint veil, so the grid reads without hiding the desk."""
WIPED_RGBA: Rgba = (0.15, 0.55, 1.0, 0.50)
CURRENT_RGBA: Rgba = (1.0, 1.0, 1.0, 0.95)
TARGET_RGBA: Rgba = (1.0, 0.60, 0.05, 0.95)
ARROW_RGBA: Rgba = (1.0, 0.60, 0.05, 0.85)
GOAL_RGBA: Rgba = (1.0, 0.15, 0.15, 0.9)
DISC_HALF_HEIGHT = 0.0008
"""Half the thickness of a disc marker (m)."""
LIFT = 0.0015
"""Height of the cell tiles above the desk top (m): above z-fighting, below the sponge."""
OUTLINE_WIDTH = 0.007
"""Cell outline line width (m): about 2 px at 320x240 in the default camera."""
CELL_GAP = 0.004
"""Gap between neighbouring tiles (m), so adjacent wiped cells stay countable."""

_IDENTITY = np.eye(3).reshape(-1)


@dataclass(frozen=True)
class GridDecor:
    """What the grid shows in one clip: wiped cells, the current cell, the planned cell."""

    spec: GridSpec
    wiped: frozenset[Cell] = field(default_factory=frozenset)
    current: Cell | None = None
    target: Cell | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "wiped", frozenset((int(r), int(c)) for r, c in self.wiped))
        for name, cell in [("current", self.current), ("target", self.target)] + [
            ("wiped", c) for c in self.wiped
        ]:
            if cell is not None and not self.spec.contains(*cell):
                raise ValueError(
                    f"{name} cell {cell} is outside the {self.spec.rows}x{self.spec.cols} grid"
                )

    def with_wiped(self, cells: Iterable[Cell]) -> GridDecor:
        return GridDecor(self.spec, self.wiped | frozenset(cells), self.current, self.target)


def _next_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None
    geom = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    return geom


def _finish(geom: mujoco.MjvGeom, emission: float = 0.35) -> None:
    geom.category = mujoco.mjtCatBit.mjCAT_DECOR
    geom.specular = 0.0
    geom.shininess = 0.0
    geom.emission = emission


def add_box(
    scene: mujoco.MjvScene,
    center: tuple[float, float, float],
    half: tuple[float, float, float],
    rgba: Rgba,
) -> None:
    """An axis-aligned box; silently skipped when the scene is full."""
    geom = _next_geom(scene)
    if geom is None:
        return
    mujoco.mjv_initGeom(
        geom,
        mujoco.mjtGeom.mjGEOM_BOX,
        np.asarray(half, dtype=float),
        np.asarray(center, dtype=float),
        _IDENTITY,
        np.asarray(rgba, dtype=np.float32),
    )
    _finish(geom)


def add_arrow(
    scene: mujoco.MjvScene,
    start: tuple[float, float, float],
    end: tuple[float, float, float],
    rgba: Rgba,
    width: float = 0.008,
) -> None:
    geom = _next_geom(scene)
    if geom is None:
        return
    mujoco.mjv_initGeom(
        geom,
        mujoco.mjtGeom.mjGEOM_ARROW,
        np.zeros(3),
        np.zeros(3),
        _IDENTITY,
        np.asarray(rgba, dtype=np.float32),
    )
    mujoco.mjv_connector(
        geom, mujoco.mjtGeom.mjGEOM_ARROW, width, np.asarray(start, float), np.asarray(end, float)
    )
    _finish(geom, emission=0.5)


def add_disc(
    scene: mujoco.MjvScene, center: tuple[float, float, float], radius: float, rgba: Rgba
) -> None:
    geom = _next_geom(scene)
    if geom is None:
        return
    mujoco.mjv_initGeom(
        geom,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        np.array([radius, DISC_HALF_HEIGHT, 0.0]),
        np.asarray(center, dtype=float),
        _IDENTITY,
        np.asarray(rgba, dtype=np.float32),
    )
    _finish(geom, emission=0.6)


def add_outline(scene: mujoco.MjvScene, spec: GridSpec, cell: Cell, z: float, rgba: Rgba) -> None:
    """Four thin bars around `cell`, just inside its edges."""
    cx, cy = spec.cell_center(*cell)
    hx, hy = spec.cell_size_x / 2, spec.cell_size_y / 2
    w = OUTLINE_WIDTH / 2
    t = 0.0008
    add_box(scene, (cx - hx + w, cy, z), (w, hy, t), rgba)
    add_box(scene, (cx + hx - w, cy, z), (w, hy, t), rgba)
    add_box(scene, (cx, cy - hy + w, z), (hx, w, t), rgba)
    add_box(scene, (cx, cy + hy - w, z), (hx, w, t), rgba)


def add_grid(scene: mujoco.MjvScene, decor: GridDecor, desk_height: float) -> None:
    """Tiles for every cell (wiped ones tinted), the current and target outlines, an arrow."""
    spec = decor.spec
    z = desk_height + LIFT
    hx = spec.cell_size_x / 2 - CELL_GAP / 2
    hy = spec.cell_size_y / 2 - CELL_GAP / 2
    for r in range(spec.rows):
        for c in range(spec.cols):
            cx, cy = spec.cell_center(r, c)
            rgba = WIPED_RGBA if (r, c) in decor.wiped else CELL_RGBA
            add_box(scene, (cx, cy, z), (hx, hy, 0.0005), rgba)
    if decor.current is not None:
        add_outline(scene, spec, decor.current, z + 0.0008, CURRENT_RGBA)
    if decor.target is not None:
        if decor.target != decor.current:
            add_outline(scene, spec, decor.target, z + 0.0010, TARGET_RGBA)
        if decor.current is not None and decor.target != decor.current:
            sx, sy = spec.cell_center(*decor.current)
            ex, ey = spec.cell_center(*decor.target)
            # Stop short of the target centre so the arrowhead does not hide the goal.
            k = 0.75
            add_arrow(
                scene,
                (sx, sy, z + 0.004),
                (sx + k * (ex - sx), sy + k * (ey - sy), z + 0.004),
                ARROW_RGBA,
            )


def tint_geom(scene: mujoco.MjvScene, geom_id: int, rgba: Rgba) -> bool:
    """Recolour the scene's copy of model geom `geom_id` for this frame; False if absent."""
    found = False
    for i in range(scene.ngeom):
        g = scene.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid == geom_id:
            g.rgba[:] = rgba
            found = True
    return found
