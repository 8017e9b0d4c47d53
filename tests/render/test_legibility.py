"""Legibility: the tool's colour follows the force, the force bar, grid decorations."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from core.envs import WipeEnv
from core.planner.grid import GridSpec
from core.render.camera import CAMERA_PRESETS, CameraPreset, resolve_camera
from core.render.decor import GridDecor
from core.render.overlay import (
    IN_BAND_RGBA,
    NO_CONTACT_RGBA,
    UNSAFE_RGBA,
    draw_force_bar,
    force_band,
    force_rgba,
)
from core.render.renderer import ClipRenderer


def test_force_bands() -> None:
    assert [force_band(f) for f in (0.0, 0.5, 1.0, 30.0, 60.0, 60.1, float("nan"))] == [
        "none",
        "none",
        "safe",
        "safe",
        "safe",
        "unsafe",
        "none",
    ]
    assert force_rgba(0.0) == NO_CONTACT_RGBA
    assert force_rgba(10.0) == IN_BAND_RGBA
    assert force_rgba(90.0) == UNSAFE_RGBA


def tool_rgba(renderer: ClipRenderer, env: WipeEnv) -> tuple[float, ...]:
    scene = renderer.renderer_for(env.scene.model).scene
    for i in range(scene.ngeom):
        g = scene.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM and g.objid == env.scene.tool_geom:
            return tuple(float(v) for v in g.rgba)
    raise AssertionError("tool geom not in the scene")


def test_sponge_colour_follows_real_contact(renderer: ClipRenderer, wipe_env: WipeEnv) -> None:
    wipe_env.reset(seed=0, options={"start": (0.45, 0.0), "goal": (0.45, 0.0)})
    # From the 0.87 m approach height down to 5 mm above the desk, not yet touching.
    while wipe_env.scene.tool_pos[2] > wipe_env.scene.desk_height + 0.005:
        wipe_env.step(wipe_env.expert_action())
    assert wipe_env.scene.tool_contact_force()[2] < 1.0
    lifted = renderer.frame(wipe_env.scene)
    assert tool_rgba(renderer, wipe_env) == pytest.approx(NO_CONTACT_RGBA)
    for _ in range(10):
        wipe_env.step(wipe_env.expert_action())
    assert wipe_env.scene.tool_contact_force()[2] > 1.0
    pressed = renderer.frame(wipe_env.scene)
    assert tool_rgba(renderer, wipe_env) == pytest.approx(IN_BAND_RGBA)
    changed = np.abs(pressed.astype(int) - lifted.astype(int)).sum(axis=2) > 60
    green = pressed[changed].astype(int)
    # Where the picture changed, it turned green (sponge tint and the force bar's fill).
    assert changed.sum() > 30
    assert (green[:, 1] - green[:, 0]).mean() > 40


def test_tint_shows_in_pixels(tmp_path: object, wipe_env: WipeEnv) -> None:
    wipe_env.reset(seed=0, options={"start": (0.45, 0.0), "goal": (0.45, 0.0)})
    r = ClipRenderer(str(tmp_path), force_bar=False)
    try:
        none, safe, unsafe = (r.frame(wipe_env.scene, force=f) for f in (0.0, 20.0, 90.0))
    finally:
        r.close()
    mask = np.abs(safe.astype(int) - none.astype(int)).sum(axis=2) > 30
    assert mask.sum() > 20  # the sponge is a few dozen pixels at 320x240
    s, u = safe[mask].astype(int), unsafe[mask].astype(int)
    assert (s[:, 1] - s[:, 0]).mean() > 50  # green
    assert (u[:, 0] - u[:, 1]).mean() > 50  # red


def test_force_bar_fill_grows_with_force() -> None:
    def filled(force: float) -> int:
        frame = np.zeros((240, 320, 3), np.uint8)
        draw_force_bar(frame, force, nominal=10.0)
        column = frame[:, 320 - 10]
        return int((column.max(axis=1) > 100).sum())

    assert filled(0.0) < filled(5.0) < filled(30.0) < filled(200.0)
    with pytest.raises(ValueError, match=r"\(240, 320\)"):
        draw_force_bar(np.zeros((240, 320), np.uint8), 1.0)


def test_grid_decor_is_drawn(renderer: ClipRenderer, wipe_env: WipeEnv, grid: GridSpec) -> None:
    wipe_env.reset(seed=0, options={"start": grid.cell_center(0, 0), "goal": (0.45, 0.0)})
    plain = renderer.frame(wipe_env.scene)
    decor = GridDecor(grid, frozenset({(0, 0), (0, 1)}), current=(0, 1), target=(1, 1))
    decorated = renderer.frame(wipe_env.scene, grid=decor, goal_xy=grid.cell_center(1, 1))
    ngeom_plain = renderer.renderer_for(wipe_env.scene.model).scene.ngeom
    assert np.abs(decorated.astype(int) - plain.astype(int)).sum(axis=2).astype(bool).mean() > 0.05
    # Tiles, two outlines, an arrow and the goal disc went into the scene, not the model.
    assert ngeom_plain >= grid.n_cells + 8 + 2
    assert wipe_env.scene.model.ngeom < ngeom_plain


def test_grid_decor_rejects_cells_off_the_grid(grid: GridSpec) -> None:
    with pytest.raises(ValueError, match=r"target cell \(4, 0\) is outside the 4x4 grid"):
        GridDecor(grid, frozenset(), current=(3, 0), target=(4, 0))
    with pytest.raises(ValueError, match="wiped cell"):
        GridDecor(grid, frozenset({(-1, 0)}))


def test_cameras(wipe_env: WipeEnv) -> None:
    model = wipe_env.scene.model
    assert isinstance(resolve_camera(model, "desk"), mujoco.MjvCamera)
    assert resolve_camera(model, "side_cam") == "side_cam"
    assert isinstance(resolve_camera(model, CAMERA_PRESETS["side"]), mujoco.MjvCamera)
    with pytest.raises(ValueError, match="'nope'"):
        resolve_camera(model, "nope")
    with pytest.raises(ValueError, match="distance"):
        CameraPreset("x", (0.0, 0.0, 0.0), 0.0, 0.0, -30.0)
