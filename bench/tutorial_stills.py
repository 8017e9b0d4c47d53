"""The tutorial's example stills: one frame of a good and of a bad preference clip per
task, filmed by the render workers' own pipeline (`PreferenceSimulator.film`, the
pretrained π_actual, the server's frame size) and shipped as small JPEGs with the pages.

Not a benchmark: rerun it when the clips' look changes (camera, overlays):
    python -m bench.tutorial_stills [OUT_DIR]   (default web/img/tutorial)
"""

from __future__ import annotations

import io
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import av
from PIL import Image

from core.clips.simulators import PreferenceSimulator, worker_renderer
from core.policy.learned import load_controller
from core.render.filmer import as_mp4
from core.types import Task

OUT = Path(__file__).resolve().parents[1] / "web" / "img" / "tutorial"
WIDTH, HEIGHT = 320, 240
"""The server's clip size (server.settings: render_width, render_height)."""
QUALITY = 82
SEED = 500


@dataclass(frozen=True)
class Example:
    task: Task
    which: str
    true_phi: float
    believed: float
    """The candidate the controller believes: the truth (good) or far from it (bad)."""
    at: float
    """Where in the clip the still is taken (fraction of its frames)."""


EXAMPLES = (
    # Wipe: near the clip's end, the press settled. Believing the desk 6 cm higher than
    # it is, the arm never reaches it: a grey sponge above the desk, an empty force bar
    # (clearer in one still than a too-hard press, whose colour stays green to ~40 N).
    Example("wipe", "good", 0.80, 0.80, 0.95),
    Example("wipe", "bad", 0.80, 0.86, 0.95),
    # Push: the last frame, where the cube came to rest; believing the cube far too
    # light, the arm misjudges the push and the cube ends beside the target.
    Example("push", "good", 0.5, 0.5, 1.0),
    Example("push", "bad", 0.5, 0.1, 1.0),
)


def _frame(mp4: Path, at: float) -> Image.Image:
    with av.open(str(mp4)) as container:
        frames = [f.to_image() for f in container.decode(video=0)]
    return frames[min(len(frames) - 1, int(at * len(frames)))]


def render(out: Path = OUT) -> dict[str, int]:
    """Write every example still to `out`; {file name: bytes}."""
    out.mkdir(parents=True, exist_ok=True)
    sizes: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as clip_dir:
        sim = PreferenceSimulator(worker_renderer(clip_dir, WIDTH, HEIGHT), load_controller)
        for ex in EXAMPLES:
            filmed = sim.film(ex.task, ex.true_phi, ex.believed, SEED)
            buf = io.BytesIO()
            _frame(as_mp4(filmed.clip).path, ex.at).save(
                buf, "JPEG", quality=QUALITY, optimize=True
            )
            name = f"{ex.task}-{ex.which}.jpg"
            (out / name).write_bytes(buf.getvalue())
            sizes[name] = len(buf.getvalue())
    return sizes


if __name__ == "__main__":
    for name, size in render(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT).items():
        print(f"{name}: {size / 1024:.1f} KiB")
