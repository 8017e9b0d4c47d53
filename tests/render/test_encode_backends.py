"""Both x264 backends (in-process PyAV, ffmpeg subprocess) and the web app's clip settings."""

from __future__ import annotations

from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from core.render.encode import ClipWriter, pyav_available
from core.render.renderer import SERVER_FPS, ClipRenderer
from tests.render.test_encode import decode, moving_frames

BACKENDS = [
    "ffmpeg",
    pytest.param(
        "pyav", marks=pytest.mark.skipif(not pyav_available(), reason="PyAV not installed")
    ),
]


@pytest.mark.parametrize("encoder", BACKENDS)
def test_backend_writes_a_browser_mp4_deterministically(tmp_path: Path, encoder: str) -> None:
    frames = moving_frames(7)

    def write(sub: str) -> bytes:
        w = ClipWriter(tmp_path / sub, 320, 240, SERVER_FPS, preset="ultrafast", threads=1)
        w.encoder = encoder
        with w:
            w.extend(frames)
            clip = w.finish()
        assert clip.path.stem == clip.key and clip.n_frames == 7
        return clip.path.read_bytes()

    data = write("a")
    assert data == write("b")  # same frames, same bytes: content addressing holds
    assert data[4:8] == b"ftyp" and b"avc1" in data
    assert 0 < data.index(b"moov") < data.index(b"mdat")  # +faststart
    path = next((tmp_path / "a").glob("*.mp4"))
    assert imageio_ffmpeg.count_frames_and_secs(str(path)) == (7, 0.7)
    meta, decoded = decode(path)
    assert "h264" in str(meta["codec"]) and "yuv420p" in str(meta["pix_fmt"])
    # Lossy, but the sliding square is where it was drawn.
    assert np.abs(decoded[3].astype(int) - frames[3].astype(int)).mean() < 6


@pytest.mark.parametrize("encoder", BACKENDS)
def test_backend_failure_raises_and_leaves_nothing(tmp_path: Path, encoder: str) -> None:
    w = ClipWriter(tmp_path, 320, 240, 10, preset="no-such-preset")
    w.encoder = encoder
    with pytest.raises(RuntimeError, match=r"ffmpeg|PyAV"), w:
        w.extend(moving_frames(3))
        w.finish()
    assert list(tmp_path.iterdir()) == []


def test_unknown_encoder_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="encoder='x264'"):
        ClipWriter(tmp_path, 320, 240, 10, encoder="x264")


def test_tick_stride_keeps_clips_real_time(tmp_path: Path) -> None:
    assert ClipRenderer(tmp_path, fps=10).tick_stride() == 2
    assert ClipRenderer(tmp_path).tick_stride() == 1
    with pytest.raises(ValueError, match="fps=15 must divide"):
        ClipRenderer(tmp_path, fps=15).tick_stride()
