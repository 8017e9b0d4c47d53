"""Frames -> H.264 MP4 that Chromium plays, written content-addressed and atomically.

libx264, yuv420p (the only 4:2:0 layout browsers decode), `+faststart` (the index
first, so playback starts before the download ends). The encoder runs in-process
through PyAV when it is installed (`av`, whose wheels bundle libx264), else in the
ffmpeg binary that imageio-ffmpeg ships, fed raw RGB frames over a pipe: a process
per clip costs ~25 ms of CPU to start, more than encoding a 2 s clip. Each clip
is streamed into a hidden temp file in the clip directory and renamed onto
`<sha256>.mp4` only when complete; the poster (`<sha256>.png`) and a small metadata
sidecar (`<sha256>.json`) are renamed into place first, so whoever sees the MP4 sees
all three. Concurrent workers writing the same name race harmlessly: `os.replace`
is atomic and the contents are identical.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import subprocess
import tempfile
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import imageio_ffmpeg
import numpy as np
from numpy.typing import NDArray
from PIL import Image

Frame = NDArray[np.uint8]
SpecKey = str | Mapping[str, Any]

ENCODING_VERSION = 2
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
    """PNG of `frame`, lightly compressed: a poster is written once per clip, on the
    render path, and zlib's level 1 is ~5x faster than the default at nearly the size."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def x264_args(preset: str, crf: int, tune: str | None, threads: int | None) -> list[str]:
    """The libx264 options of a clip (yuv420p, faststart, no metadata: deterministic bytes)."""
    out = ["-c:v", "libx264", "-pix_fmt", "yuv420p", "-preset", preset, "-crf", str(crf)]
    if tune:
        out += ["-tune", tune]
    if threads is not None:
        out += ["-threads", str(threads)]
    return [*out, "-movflags", "+faststart", "-map_metadata", "-1", "-fflags", "+bitexact"]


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

    @property
    def size(self) -> int:
        """The MP4's size in bytes."""
        return self.path.stat().st_size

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


ENCODERS = ("auto", "pyav", "ffmpeg")


@functools.cache
def pyav_available() -> bool:
    try:
        import av
    except ImportError:
        return False
    return "libx264" in av.codecs_available


def default_encoder() -> str:
    """What "auto" picks: "pyav" when PyAV with libx264 is installed, else "ffmpeg"."""
    return "pyav" if pyav_available() else "ffmpeg"


class _FfmpegEncoder:
    """libx264 in an ffmpeg subprocess, raw RGB frames over its stdin."""

    def __init__(self, path: Path, width: int, height: int, fps: int, x264: list[str]) -> None:
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-nostdin",
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{width}x{height}",
            "-r",
            str(fps),
            "-i",
            "-",
            *x264,
            "-f",
            "mp4",
            str(path),
        ]
        # ffmpeg's few error lines go to a temp file: a pipe nobody reads could fill up.
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed by kill/close
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._stderr
        )

    def _error(self, what: str) -> RuntimeError:
        self._stderr.seek(0)
        err = self._stderr.read()[-2000:].decode(errors="replace").strip()
        return RuntimeError(f"ffmpeg {what}: {err}")

    def write(self, frame: Frame) -> None:
        assert self._proc.stdin is not None
        try:
            self._proc.stdin.write(np.ascontiguousarray(frame).data.cast("B"))
        except BrokenPipeError:
            self._proc.wait()
            raise self._error(f"exited ({self._proc.returncode})") from None

    def close(self) -> None:
        assert self._proc.stdin is not None
        with contextlib.suppress(BrokenPipeError):
            self._proc.stdin.close()
        if self._proc.wait() != 0:
            raise self._error(f"failed ({self._proc.returncode})")
        self._stderr.close()

    def kill(self) -> None:
        with contextlib.suppress(Exception):
            if self._proc.stdin is not None:
                self._proc.stdin.close()
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        self._stderr.close()


class _PyavEncoder:
    """libx264 in this process through PyAV: no process start, no pipe."""

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        fps: int,
        preset: str,
        crf: int,
        tune: str | None,
        threads: int | None,
    ) -> None:
        import av

        self._av = av
        opts = {"preset": preset, "crf": str(crf), **({"tune": tune} if tune else {})}
        path.touch()  # the (hidden) name exists from the first frame, as with ffmpeg
        try:
            self._box = av.open(str(path), "w", format="mp4", options={"movflags": "+faststart"})
            self._box.flags |= 1 << 3  # AVFMT_FLAG_BITEXACT: no muxer version in the file
            stream = self._box.add_stream("libx264", rate=fps, options=opts)
            stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
            stream.codec_context.thread_count = threads or 0
            stream.codec_context.flags |= av.codec.context.Flags.bitexact
            self._stream = stream
        except av.FFmpegError as err:
            raise RuntimeError(f"PyAV libx264 could not start: {err}") from None

    def write(self, frame: Frame) -> None:
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        try:
            self._box.mux(self._stream.encode(vf))
        except self._av.FFmpegError as err:
            raise RuntimeError(f"PyAV libx264 failed: {err}") from None

    def close(self) -> None:
        try:
            self._box.mux(self._stream.encode(None))
            self._box.close()
        except self._av.FFmpegError as err:
            raise RuntimeError(f"PyAV libx264 failed: {err}") from None

    def kill(self) -> None:
        with contextlib.suppress(Exception):
            self._box.close()


class ClipWriter:
    """Streams frames into the encoder as they are rendered; `finish()` publishes the clip.

    Use as a context manager: leaving the block by an exception (or without
    `finish`) removes the temp file, so nothing partial is ever left behind.

    `preset`/`tune`/`threads` are x264's: a render worker's clips are a second or two
    long, so it encodes with `ultrafast` and one thread (see `core.render.renderer`);
    the defaults keep the smaller files of `veryfast` for offline use. `encoder`:
    "auto" (PyAV if installed, else ffmpeg), "pyav" or "ffmpeg".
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
        tune: str | None = "animation",
        threads: int | None = None,
        poster_index: int = 0,
        encoder: str = "auto",
    ) -> None:
        if encoder not in ENCODERS:
            raise ValueError(f"encoder={encoder!r} must be one of {ENCODERS}")
        if encoder == "pyav" and not pyav_available():
            raise ValueError("encoder='pyav' needs PyAV (`pip install av`) with libx264")
        self.clip_dir = Path(clip_dir)
        self.width, self.height = check_size(width, height)
        self.fps = check_fps(fps)
        self.key = key
        self.crf = crf
        self.preset = preset
        self.tune = tune
        self.threads = threads
        self.poster_index = poster_index
        self.encoder = encoder if encoder != "auto" else default_encoder()
        self.n_frames = 0
        self._poster: Frame | None = None
        self._last: Frame | None = None
        self._tmp = self.clip_dir / f"{PARTIAL_PREFIX}{uuid.uuid4().hex}.mp4"
        self._enc: _FfmpegEncoder | _PyavEncoder | None = None
        self._closed = False

    @property
    def closed(self) -> bool:
        """True once finished or aborted (a second finish/append raises)."""
        return self._closed

    def _open(self) -> _FfmpegEncoder | _PyavEncoder:
        self.clip_dir.mkdir(parents=True, exist_ok=True)
        size = (self._tmp, self.width, self.height, self.fps)
        if self.encoder == "pyav":
            return _PyavEncoder(*size, self.preset, self.crf, self.tune, self.threads)
        return _FfmpegEncoder(*size, x264_args(self.preset, self.crf, self.tune, self.threads))

    def append(self, frame: Frame) -> None:
        if self._closed:
            raise RuntimeError("clip writer is already finished or aborted")
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame {self.n_frames} is {frame.shape} {frame.dtype}; expected "
                f"({self.height}, {self.width}, 3) uint8"
            )
        if self._enc is None:
            self._enc = self._open()
        self._enc.write(frame)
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
        assert self._enc is not None and self._last is not None
        self._closed = True
        try:
            poster = self._poster if self._poster is not None else self._last
            enc, self._enc = self._enc, None
            try:
                enc.close()
            except BaseException:
                enc.kill()
                raise
            key = self.key or file_sha256(self._tmp)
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
        self._cleanup()

    def _cleanup(self) -> None:
        enc, self._enc = self._enc, None
        if enc is not None:
            enc.kill()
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
