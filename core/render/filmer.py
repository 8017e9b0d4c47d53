"""What the filming hooks (core/clips/filming.py) film with: pixels or poses.

`ClipRenderer` (EGL frames -> MP4) and `StateRecorder` (body poses -> a state clip the
page draws) both satisfy `Filmer`, so a clip is filmed by one code path whichever way it
is drawn.
"""

from __future__ import annotations

from types import TracebackType
from typing import Any, Protocol

from core.render.camera import CameraLike
from core.render.decor import GridDecor
from core.render.encode import Clip
from core.render.state_clip import StateClip
from core.sim.scene import Scene

FinishedClip = Clip | StateClip
"""An MP4 in the clip directory, or a state clip's bytes."""


class ClipSink(Protocol):
    def append(self, frame: Any) -> None: ...

    def finish(self) -> FinishedClip: ...

    def __enter__(self) -> ClipSink: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class Filmer(Protocol):
    fps: int

    def tick_stride(self, tick_hz: int = ...) -> int: ...

    def frame(
        self,
        scene: Scene,
        *,
        force: float | None = None,
        nominal_force: float | None = None,
        grid: GridDecor | None = None,
        goal_xy: tuple[float, float] | None = None,
        camera: CameraLike | None = None,
    ) -> Any: ...

    def writer(self, spec_key: Any = None, poster_index: int = 0) -> ClipSink: ...


def as_mp4(clip: FinishedClip) -> Clip:
    """A clip filmed by a `ClipRenderer`; TypeError for a state clip (draw it with
    `core.render.state_video` for its pixels)."""
    if isinstance(clip, StateClip):
        raise TypeError("a state clip has no MP4: film it with a ClipRenderer")
    return clip


def mp4_bytes(clip: FinishedClip) -> bytes:
    """The MP4 of a clip filmed by a `ClipRenderer`; TypeError for a state clip."""
    return as_mp4(clip).path.read_bytes()
