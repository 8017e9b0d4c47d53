"""Frames -> H.264 MP4 that Chromium plays, written content-addressed and atomically.

libx264 through imageio-ffmpeg, yuv420p (the only 4:2:0 layout browsers decode),
`+faststart` (the index first, so playback starts before the download ends). Each clip
is streamed into a hidden temp file in the clip directory and renamed onto
`<sha256>.mp4` only when complete; the poster (`<sha256>.png`) and a small metadata
sidecar (`<sha256>.json`) are renamed into place first, so whoever sees the MP4 sees
all three. Concurrent workers writing the same name race harmlessly: `os.replace`
is atomic and the contents are identical.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import uuid
from collections.abc import Generator, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
from numpy.typing import NDArray

Frame = NDArray[np.uint8]
SpecKey = str | Mapping[str, Any]

ENCODING_VERSION = 1
"""Bump when the encoding or the look of clips changes: spec-keyed names change with it."""
PARTIAL_PREFIX = ".partial-"
MIN_FPS, MAX_FPS = 1, 60
MIN_SIDE = 16


def check_size(width: int, height: int) -> tuple[int, int]:
    """Even sides of at least 16 px (yuv420p halves the chroma planes), else ValueError."""
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ValueError(f"{name}={v!r} must be an int")
    if width < MIN_SIDE or height < MIN_SIDE or width % 2 or height % 2:
        raise ValueError(
            f"clip size {width}x{height} must have even sides of at least {MIN_SIDE} px "
            "(H.264 yuv420p)"
        )
    return int(width), int(height)


def check_fps(fps: int) -> int:
    if (
        isinstance(fps, bool)
        or not isinstance(fps, int | np.integer)
        or not (MIN_FPS <= fps <= MAX_FPS)
    ):
        raise ValueError(f"fps={fps!r} must be an int in {MIN_FPS}..{MAX_FPS}")
    return int(fps)


def spec_digest(spec: SpecKey, settings: Mapping[str, Any]) -> str:
    """sha256 of a canonical JSON of the clip's spec plus the render settings."""
    body = {"spec": spec, "render": dict(settings), "v": ENCODING_VERSION}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, set | frozenset | tuple):
        return sorted(obj) if isinstance(obj, set | frozenset) else list(obj)
    raise TypeError(f"spec key value {obj!r} ({type(obj).__name__}) is not JSON-serialisable")


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def png_bytes(frame: Frame) -> bytes:
    data: bytes = iio.imwrite("<bytes>", frame, extension=".png")
    return data


@dataclass(frozen=True)
class Clip:
    """A finished clip in the clip directory."""

    path: Path
    """`<clip_dir>/<key>.mp4`."""
    key: str
    """sha256 hex: of the spec key and settings when given, else of the MP4's bytes."""
    n_frames: int
    fps: int
    width: int
    height: int
    poster_png: bytes
    """The poster frame (the first frame unless chosen otherwise), PNG-encoded."""
    cached: bool = False
    """True when a spec-keyed clip was already on disk and nothing was rendered."""

    @property
    def poster_path(self) -> Path:
        return self.path.with_suffix(".png")

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps

    def meta(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "n_frames": self.n_frames,
            "fps": self.fps,
            "width": self.width,
            "height": self.height,
        }


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{PARTIAL_PREFIX}{uuid.uuid4().hex}{path.suffix}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def load_clip(clip_dir: Path, key: str) -> Clip | None:
    """The complete clip `key` in `clip_dir`, or None when it is not (fully) there."""
    mp4, meta_path, poster = (clip_dir / f"{key}{ext}" for ext in (".mp4", ".json", ".png"))
    if not mp4.is_file():
        return None
    try:
        meta = json.loads(meta_path.read_text())
        png = poster.read_bytes()
    except (OSError, ValueError):
        return None
    return Clip(
        mp4,
        key,
        int(meta["n_frames"]),
        int(meta["fps"]),
        int(meta["width"]),
        int(meta["height"]),
        png,
        cached=True,
    )


class ClipWriter:
    """Streams frames into ffmpeg as they are rendered; `finish()` publishes the clip.

    Use as a context manager: leaving the block by an exception (or without
    `finish`) removes the temp file, so nothing partial is ever left behind.
    """

    def __init__(
        self,
        clip_dir: Path,
        width: int,
        height: int,
        fps: int,
        *,
        key: str | None = None,
        crf: int = 23,
        preset: str = "veryfast",
        poster_index: int = 0,
    ) -> None:
        self.clip_dir = Path(clip_dir)
        self.width, self.height = check_size(width, height)
        self.fps = check_fps(fps)
        self.key = key
        self.crf = crf
        self.preset = preset
        self.poster_index = poster_index
        self.n_frames = 0
        self._poster: Frame | None = None
        self._last: Frame | None = None
        self._tmp = self.clip_dir / f"{PARTIAL_PREFIX}{uuid.uuid4().hex}.mp4"
        self._gen: Generator[None, bytes | None, None] | None = None
        self._closed = False

    @property
    def closed(self) -> bool:
        """True once finished or aborted (a second finish/append raises)."""
        return self._closed

    def _open(self) -> None:
        self.clip_dir.mkdir(parents=True, exist_ok=True)
        gen = imageio_ffmpeg.write_frames(
            str(self._tmp),
            (self.width, self.height),
            fps=self.fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=None,
            bitrate=None,
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=[
                "-preset",
                self.preset,
                "-crf",
                str(self.crf),
                "-tune",
                "animation",
                "-movflags",
                "+faststart",
                "-map_metadata",
                "-1",
                "-fflags",
                "+bitexact",
            ],
        )
        gen.send(None)
        self._gen = gen

    def append(self, frame: Frame) -> None:
        if self._closed:
            raise RuntimeError("clip writer is already finished or aborted")
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame {self.n_frames} is {frame.shape} {frame.dtype}; expected "
                f"({self.height}, {self.width}, 3) uint8"
            )
        if self._gen is None:
            self._open()
        assert self._gen is not None
        self._gen.send(np.ascontiguousarray(frame).tobytes())
        if self.n_frames == self.poster_index:
            self._poster = frame.copy()
        self._last = frame
        self.n_frames += 1

    def extend(self, frames: Iterable[Frame]) -> None:
        for frame in frames:
            self.append(frame)

    def finish(self) -> Clip:
        """Close the encoder, name the file by its key and rename it into place."""
        if self._closed:
            raise RuntimeError("clip writer is already finished or aborted")
        if self.n_frames == 0:
            self.abort()
            raise ValueError("a clip needs at least one frame, got 0")
        assert self._gen is not None and self._last is not None
        self._closed = True
        try:
            self._gen.close()
            self._gen = None
            key = self.key or file_sha256(self._tmp)
            poster = self._poster if self._poster is not None else self._last
            clip = Clip(
                self.clip_dir / f"{key}.mp4",
                key,
                self.n_frames,
                self.fps,
                self.width,
                self.height,
                png_bytes(poster),
            )
            _atomic_write_bytes(clip.poster_path, clip.poster_png)
            _atomic_write_bytes(clip.path.with_suffix(".json"), json.dumps(clip.meta()).encode())
            os.replace(self._tmp, clip.path)
            return clip
        finally:
            self._cleanup()

    def abort(self) -> None:
        self._closed = True
        if self._gen is not None:
            with contextlib.suppress(Exception):
                self._gen.close()
            self._gen = None
        self._cleanup()

    def _cleanup(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self._tmp.unlink()

    def __enter__(self) -> ClipWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._closed:
            self.abort()
