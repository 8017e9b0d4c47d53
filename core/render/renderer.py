"""`ClipRenderer`: long-lived offscreen renderers, decorated frames, finished clips.

Opening a `mujoco.Renderer` (an EGL context plus the model's GPU assets) costs
about 0.2-0.5 s on llvmpipe, more than rendering a whole clip, so one is kept per
(model, width, height) for the life of the ClipRenderer. Keep one ClipRenderer per
worker thread: a GL context is current on one thread at a time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

import mujoco

from core.render.camera import DEFAULT_CAMERA, CameraLike, Inset, camera_inset, resolve_camera
from core.render.decor import GOAL_RGBA, GridDecor, add_disc, add_grid, tint_geom
from core.render.encode import (
    Clip,
    ClipWriter,
    Frame,
    SpecKey,
    check_fps,
    check_size,
    load_clip,
    spec_digest,
)
from core.render.overlay import INSET_BORDER, draw_force_bar, force_rgba
from core.sim.scene import Scene
from core.tasks import task_spec

DEFAULT_WIDTH, DEFAULT_HEIGHT = 320, 240
TICK_HZ = 20
"""The policy (control) rate: one simulation tick per 1/20 s."""
DEFAULT_FPS = 20
"""One frame per 20 Hz policy tick: clips play in real time."""
SERVER_FPS = 10
"""The web app's clips: one frame every second tick, still in real time. A frame costs
~3 ms to render and ~1 ms to encode on llvmpipe at 320x240, so this halves a clip's
cost; the arm moves a few cm per 0.1 s, smooth enough to follow the sponge, the
force colour and the wiped cells (the last state of a step is always shown)."""
SERVER_PRESET = "ultrafast"
"""x264 preset of the web app's clips: ~40% less encoder CPU than `veryfast` for
files about twice the size (~60 kB for a 2 s clip at 320x240)."""
DEFAULT_MSAA_SAMPLES = 0
"""llvmpipe renders 320x240 ~2.5x faster without MSAA (4 samples is MuJoCo's default);
the edges stay acceptable at clip sizes, and H.264 softens them anyway."""
DEFAULT_SLICES = 12
"""Cylinder/capsule tessellation (MuJoCo's default is 28): ~1.5x faster, links still round."""


INSET_MARGIN = 4
"""Pixels between the frame's corner and an inset's picture: a 2-pixel border on even
pixels (H.264's 4:2:0 chroma blocks), so the desk's colour does not bleed into it."""

PLAIN_PLANE_RGBA = (0.6, 0.6, 0.62, 1.0)
"""The floor's colour without its checker texture."""


def untextured_planes(scene: mujoco.MjvScene) -> None:
    """Give planes (the floor) a plain grey: with textures off they would show their
    material's white. Sampling the floor's checker texture is ~1/3 of a 320x240 frame
    on llvmpipe, for a floor that is a sliver at the image's edge."""
    for i in range(scene.ngeom):
        g = scene.geoms[i]
        if g.type == mujoco.mjtGeom.mjGEOM_PLANE:
            g.rgba[:] = PLAIN_PLANE_RGBA


SHADOW_RGBA = (0.05, 0.05, 0.07, 0.85)
SHADOW_RADIUS, SHADOW_LIFT = 0.02, 0.0008
"""The inset's mark below the tool (m): its radius and height above the desk top."""
GOAL_DISC_RADIUS, GOAL_DISC_LIFT = 0.012, 0.003
"""The goal disc of a preference clip (m): its radius and height above the desk top."""


def hide_arm(mj_scene: mujoco.MjvScene, scene: Scene) -> None:
    """Make the arm's links invisible in this frame (a view from above would show their
    top, not the cube): every model geom on a moving body but the tool and the cube."""
    body_of = scene.model.geom_bodyid
    keep = {0, scene.cube_body}
    for i in range(mj_scene.ngeom):
        g = mj_scene.geoms[i]
        if (
            g.objtype == mujoco.mjtObj.mjOBJ_GEOM
            and g.objid != scene.tool_geom
            and int(body_of[g.objid]) not in keep
        ):
            g.rgba[3] = 0.0


def measured_force(scene: Scene) -> float:
    """The tool's contact force now (N): normal (z) for the sponge, magnitude for the pusher."""
    return task_spec(scene.task).contact.shown_force(scene)


class ClipRenderer:
    """Renders decorated frames of a `Scene` and turns them into content-addressed clips."""

    def __init__(
        self,
        clip_dir: Path | str,
        width: int = DEFAULT_WIDTH,
        height: int = DEFAULT_HEIGHT,
        fps: int = DEFAULT_FPS,
        camera: CameraLike = DEFAULT_CAMERA,
        *,
        force_bar: bool = True,
        tint_tool: bool = True,
        crf: int = 23,
        preset: str = "veryfast",
        tune: str | None = "animation",
        threads: int | None = None,
        msaa_samples: int = DEFAULT_MSAA_SAMPLES,
        slices: int = DEFAULT_SLICES,
        textures: bool = True,
        encoder: str = "auto",
        insets: bool = True,
    ) -> None:
        self.clip_dir = Path(clip_dir)
        self.width, self.height = check_size(width, height)
        self.fps = check_fps(fps)
        self.camera = camera
        self.force_bar = force_bar
        self.tint_tool = tint_tool
        self.crf = crf
        self.preset = preset
        self.tune = tune
        self.threads = threads
        if msaa_samples < 0 or slices < 3:
            raise ValueError(f"msaa_samples={msaa_samples} must be >= 0 and slices={slices} >= 3")
        self.msaa_samples = msaa_samples
        self.slices = slices
        self.textures = textures
        self.insets = insets
        """Draw a preset's close inset view (`core.render.camera.Inset`); off for ablations."""
        self.encoder = encoder
        """x264 in-process (PyAV) or in an ffmpeg subprocess: see `core.render.encode`."""
        self._option = mujoco.MjvOption()
        if not textures:
            self._option.flags[mujoco.mjtVisFlag.mjVIS_TEXTURE] = 0
        self.renderers_created = 0
        """How many GL renderers this object opened (reuse keeps it at one per model)."""
        # id(model) -> (model, renderer): holding the model keeps its id from being reused.
        self._renderers: dict[tuple[int, int, int], tuple[mujoco.MjModel, mujoco.Renderer]] = {}

    # -- renderers --------------------------------------------------------------------
    def renderer_for(
        self, model: mujoco.MjModel, size: tuple[int, int] | None = None
    ) -> mujoco.Renderer:
        """The cached renderer for `model` at this size (or `size`, an inset's); opens
        one on first use."""
        width, height = (self.width, self.height) if size is None else size
        key = (id(model), width, height)
        hit = self._renderers.get(key)
        if hit is not None:
            return hit[1]
        vis = model.vis.global_
        # The offscreen buffer must hold the frame; widen the model's if asked for more.
        vis.offwidth = max(int(vis.offwidth), width)
        vis.offheight = max(int(vis.offheight), height)
        # Multisampling and tessellation are read once, when the GL context is made:
        # set ours for the context only and leave the model as it was.
        q = model.vis.quality
        saved = (q.offsamples, q.numslices, q.numstacks)
        q.offsamples, q.numslices, q.numstacks = (
            self.msaa_samples,
            self.slices,
            max(4, self.slices * 2 // 3),
        )
        try:
            renderer = mujoco.Renderer(model, height, width)
        finally:
            q.offsamples, q.numslices, q.numstacks = saved
        self._renderers[key] = (model, renderer)
        self.renderers_created += 1
        return renderer

    def release(self, model: mujoco.MjModel) -> None:
        """Close the renderers of `model`, frame and insets (when its env is discarded)."""
        for key in [k for k in self._renderers if k[0] == id(model)]:
            self._renderers.pop(key)[1].close()

    def close(self) -> None:
        for _, renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def __enter__(self) -> ClipRenderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def tick_stride(self, tick_hz: int = TICK_HZ) -> int:
        """Record a frame every this many `tick_hz` simulation ticks, so a clip at `fps`
        plays in real time; ValueError when `fps` does not divide `tick_hz`."""
        if tick_hz % self.fps:
            raise ValueError(f"fps={self.fps} must divide the tick rate {tick_hz} Hz")
        return tick_hz // self.fps

    # -- frames -----------------------------------------------------------------------
    def frame(
        self,
        scene: Scene,
        *,
        force: float | None = None,
        nominal_force: float | None = None,
        grid: GridDecor | None = None,
        goal_xy: tuple[float, float] | None = None,
        camera: CameraLike | None = None,
    ) -> Frame:
        """One decorated frame of the scene's current state (a new H x W x 3 uint8 array).

        `force` (N) colours the tool and fills the force bar; by default it is read
        from the contacts now. `grid` draws the cells; `goal_xy` a goal disc on the desk.
        """
        camera = self.camera if camera is None else camera
        f = measured_force(scene) if force is None else float(force)
        renderer = self.renderer_for(scene.model)
        image = self._render(renderer, scene, resolve_camera(scene.model, camera), f, grid, goal_xy)
        inset = camera_inset(camera) if self.insets else None
        if inset is not None:
            self._paste_inset(image, scene, inset, f, grid, goal_xy)
        if self.force_bar:
            draw_force_bar(image, f, nominal_force)
        return image

    def _render(
        self,
        renderer: mujoco.Renderer,
        scene: Scene,
        cam: mujoco.MjvCamera | str,
        force: float,
        grid: GridDecor | None,
        goal_xy: tuple[float, float] | None,
    ) -> Frame:
        renderer.update_scene(scene.data, camera=cam, scene_option=self._option)
        self._decorate(renderer.scene, scene, force, grid, goal_xy)
        image: Frame = renderer.render()
        return image

    def _decorate(
        self,
        mj_scene: mujoco.MjvScene,
        scene: Scene,
        force: float,
        grid: GridDecor | None,
        goal_xy: tuple[float, float] | None,
    ) -> None:
        if not self.textures:
            untextured_planes(mj_scene)
        if self.tint_tool:
            tint_geom(mj_scene, scene.tool_geom, force_rgba(force))
        if grid is not None:
            add_grid(mj_scene, grid, scene.desk_height)
        if goal_xy is not None:
            add_disc(
                mj_scene,
                (goal_xy[0], goal_xy[1], scene.desk_height + GOAL_DISC_LIFT),
                GOAL_DISC_RADIUS,
                GOAL_RGBA,
            )

    def _paste_inset(
        self,
        image: Frame,
        scene: Scene,
        inset: Inset,
        force: float,
        grid: GridDecor | None,
        goal_xy: tuple[float, float] | None,
    ) -> None:
        """Render the inset view and paste it, framed, into the top-left corner."""
        w, h = inset.size(self.width)
        renderer = self.renderer_for(scene.model, (w, h))
        renderer.update_scene(scene.data, camera=inset.mjv_camera(scene), scene_option=self._option)
        mj_scene = renderer.scene
        self._decorate(mj_scene, scene, force, grid, goal_xy)
        if inset.xray:
            hide_arm(mj_scene, scene)
        if inset.shadow:
            x, y = scene.tool_pos[:2]
            centre = (float(x), float(y), scene.desk_height + SHADOW_LIFT)
            add_disc(mj_scene, centre, SHADOW_RADIUS, SHADOW_RGBA)
        small: Frame = renderer.render()
        m = INSET_MARGIN
        image[m - 2 : m + h + 2, m - 2 : m + w + 2] = INSET_BORDER
        image[m : m + h, m : m + w] = small

    # -- clips ------------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        """What changes the pixels besides the spec: part of every spec-keyed name."""
        cam = self.camera
        return {
            "width": self.width,
            "height": self.height,
            "fps": self.fps,
            "camera": cam if isinstance(cam, str) else dataclasses.asdict(cam),
            "insets": self.insets,
            "force_bar": self.force_bar,
            "tint_tool": self.tint_tool,
            "crf": self.crf,
            "preset": self.preset,
            "tune": self.tune,
            "msaa_samples": self.msaa_samples,
            "slices": self.slices,
            "textures": self.textures,
        }

    def key_for(self, spec_key: SpecKey) -> str:
        return spec_digest(spec_key, self.settings())

    def lookup(self, spec_key: SpecKey) -> Clip | None:
        """The finished clip for `spec_key` if one is already on disk."""
        return load_clip(self.clip_dir, self.key_for(spec_key))

    def writer(self, spec_key: SpecKey | None = None, poster_index: int = 0) -> ClipWriter:
        """A streaming writer; named by `spec_key` (with these settings) or by content."""
        key = None if spec_key is None else self.key_for(spec_key)
        return ClipWriter(
            self.clip_dir,
            self.width,
            self.height,
            self.fps,
            key=key,
            crf=self.crf,
            preset=self.preset,
            tune=self.tune,
            threads=self.threads,
            poster_index=poster_index,
            encoder=self.encoder,
        )

    def write_clip(
        self, frames: Iterable[Frame], spec_key: SpecKey | None = None, poster_index: int = 0
    ) -> Clip:
        """Encode `frames` into `<clip_dir>/<key>.mp4`; ValueError for no or misshapen frames."""
        with self.writer(spec_key, poster_index) as w:
            w.extend(frames)
            return w.finish()
