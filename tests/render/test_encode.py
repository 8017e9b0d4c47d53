"""Encoding: valid browser MP4s, content addressing, atomic publication, bad input."""

from __future__ import annotations

import hashlib
from pathlib import Path

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest

from core.envs import WipeEnv
from core.render.encode import PARTIAL_PREFIX, ClipWriter, check_size
from core.render.renderer import ClipRenderer

Frames = list[np.ndarray]


def moving_frames(n: int = 10, width: int = 320, height: int = 240) -> Frames:
    """A bright square sliding over a gradient: cheap, deterministic, clearly moving."""
    base = np.zeros((height, width, 3), np.uint8)
    base[..., 0] = np.linspace(0, 255, width, dtype=np.uint8)[None, :]
    base[..., 2] = np.linspace(0, 255, height, dtype=np.uint8)[:, None]
    frames = []
    for i in range(n):
        f = base.copy()
        x = 10 + 12 * i
        f[100:140, x : x + 40] = 255
        frames.append(f)
    return frames


def decode(path: Path) -> tuple[dict[str, object], Frames]:
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]
    return meta, frames


def test_clip_is_a_faststart_h264_mp4(renderer: ClipRenderer) -> None:
    clip = renderer.write_clip(moving_frames(10))
    data = clip.path.read_bytes()
    assert data[4:8] == b"ftyp"
    assert b"avc1" in data
    # +faststart: the index (moov) precedes the media data (mdat).
    assert 0 < data.index(b"moov") < data.index(b"mdat")
    assert imageio_ffmpeg.count_frames_and_secs(str(clip.path)) == (10, 0.5)
    meta, frames = decode(clip.path)
    assert "h264" in str(meta["codec"]) and "yuv420p" in str(meta["pix_fmt"])
    assert len(frames) == 10 and frames[0].shape == (240, 320, 3)
    assert (clip.n_frames, clip.fps, clip.duration_s) == (10, 20, 0.5)
    poster = iio.imread(clip.poster_png)
    assert poster.shape == (240, 320, 3)
    assert clip.poster_path.read_bytes() == clip.poster_png


def test_content_addressed_names(renderer: ClipRenderer) -> None:
    frames = moving_frames(6)
    a = renderer.write_clip(frames)
    b = renderer.write_clip(frames)
    assert a.path == b.path  # x264 is deterministic: same frames, same bytes
    assert a.path.stem == hashlib.sha256(a.path.read_bytes()).hexdigest()
    other = renderer.write_clip(moving_frames(7))
    assert other.path != a.path


def test_spec_key_names_and_lookup(renderer: ClipRenderer) -> None:
    spec = {"kind": "test", "seed": 3, "phi": [0.78, 0.81]}
    assert renderer.lookup(spec) is None
    a = renderer.write_clip(moving_frames(4), spec_key=spec)
    b = renderer.write_clip(moving_frames(5), spec_key=dict(reversed(list(spec.items()))))
    assert a.path == b.path == renderer.clip_dir / f"{renderer.key_for(spec)}.mp4"
    hit = renderer.lookup(spec)
    assert hit is not None and hit.cached and hit.path == a.path and hit.n_frames == 5
    assert renderer.key_for({**spec, "seed": 4}) != renderer.key_for(spec)


def test_atomic_write_never_exposes_partial_files(tmp_path: Path) -> None:
    frames = moving_frames(8)
    with ClipWriter(tmp_path, 320, 240, 20) as w:
        w.extend(frames[:4])
        names = [p.name for p in tmp_path.iterdir()]
        assert names and all(n.startswith(PARTIAL_PREFIX) for n in names)
        w.extend(frames[4:])
        clip = w.finish()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"{clip.key}{ext}" for ext in (".json", ".mp4", ".png")
    )


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="boom"), ClipWriter(tmp_path, 320, 240, 20) as w:
        w.extend(moving_frames(3))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match=r"frame 0 is \(240, 322, 3\)"):
        ClipWriter(tmp_path, 320, 240, 20).append(np.zeros((240, 322, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_bad_sizes_and_empty_clips(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="321x240"):
        ClipRenderer(tmp_path, 321, 240)
    with pytest.raises(ValueError, match="320x239"):
        check_size(320, 239)
    with pytest.raises(ValueError, match="8x8"):
        check_size(8, 8)
    with pytest.raises(ValueError, match="fps=0"):
        ClipRenderer(tmp_path, fps=0)
    with pytest.raises(ValueError, match="got 0"):
        ClipRenderer(tmp_path).write_clip([])
    assert list(tmp_path.iterdir()) == []


def test_renderer_is_reused_across_clips(tmp_path: Path, wipe_env: WipeEnv) -> None:
    r = ClipRenderer(tmp_path, 160, 120)
    try:
        wipe_env.reset(seed=0)
        first = r.renderer_for(wipe_env.scene.model)
        r.write_clip([r.frame(wipe_env.scene) for _ in range(2)])
        r.write_clip([r.frame(wipe_env.scene) for _ in range(3)])
        assert r.renderers_created == 2  # the frame's and its grid inset's, both kept
        assert r.renderer_for(wipe_env.scene.model) is first
        # The model's own visual settings are untouched by the renderer's choices.
        assert wipe_env.scene.model.vis.quality.offsamples == 4
    finally:
        r.close()
