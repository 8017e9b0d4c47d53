"""`coachlab experiment legibility --frames browser`: the pixel teacher on the page's frames."""

from __future__ import annotations

import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest

from core.clips import PreferenceSimulator
from core.experiments.browser_films import chromium_path, frame_indices
from core.experiments.legibility import GAPS, TASKS, run
from core.render.renderer import SERVER_FPS


def test_frames_are_the_egl_clips_frames() -> None:
    # core.render.state_video.state_frames: every second 20 Hz tick and the last one.
    assert frame_indices(7, SERVER_FPS) == [0, 2, 4, 6]
    assert frame_indices(8, SERVER_FPS) == [0, 2, 4, 6, 7]
    assert frame_indices(1, SERVER_FPS) == [0]
    with pytest.raises(ValueError, match="divide"):
        frame_indices(8, 3)


def test_frames_must_be_known(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="frames"):
        run(tmp_path, quick=True, seed=0, frames="png")


def test_only_legibility_takes_frames(tmp_path: Path) -> None:
    from coachlab.cli import main

    with pytest.raises(SystemExit, match="legibility"):
        main(["experiment", "fig4a", "--quick", "--frames", "browser", "--out", str(tmp_path)])


def _browser_available() -> None:
    missing = []
    if importlib.util.find_spec("playwright") is None:
        missing.append("Playwright")
    try:
        chromium_path()
    except RuntimeError:
        missing.append("Chromium")
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"{' and '.join(missing)} missing but CI is set: .ci/run installs them")
        pytest.skip(f"no {' or '.join(missing)} on this machine")


@pytest.mark.browser
def test_quick_run_on_browser_frames(tmp_path: Path) -> None:
    _browser_available()
    summary = run(tmp_path, quick=True, seed=0, frames="browser")
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["frames"] == "browser" and on_disk["agreement"] == summary["agreement"]
    # The same summary as an EGL run: the same keys, agreement by task and gap.
    assert set(summary) == {"agreement", "sysid", "frames", "pairs", "config"}
    assert "three.js" in summary["config"]["clips"]
    for task in TASKS:
        assert set(summary["agreement"][task]) == set(GAPS)
        assert all(0.0 <= v <= 1.0 for v in summary["agreement"][task].values())
        # What the page draws reads as well as the EGL clips, two or more steps apart.
        assert summary["agreement"][task]["3+"] >= 0.8
        assert set(summary["sysid"][task]) == {"perfect", "pixel", "floor", "pixel_over_perfect"}
        curve = summary["sysid"][task]["pixel"]["mean_error"]
        assert len(curve) == summary["config"]["sysid_steps"] + 1
    for name in ("legibility.csv", "legibility_sysid.csv", "legibility_agreement.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_a_missing_chromium_is_said_plainly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from coachlab.cli import main
    from core.experiments import browser_films

    def nowhere(given: str | None = None) -> str:
        raise browser_films.BrowserUnavailable("browser frames need Chromium: install it")

    monkeypatch.setattr(browser_films, "chromium_path", nowhere)
    with pytest.raises(SystemExit, match="need Chromium"):
        main(["experiment", "legibility", "--quick", "--frames", "browser", "--out", str(tmp_path)])


@pytest.mark.browser
def test_the_page_inset_follows_this_worlds_push_target() -> None:
    """The push inset looks down on where this world put the target (a world-body site
    the clip moves), as MuJoCo's does, not where the manifest's model has it."""
    _browser_available()
    from core.experiments.browser_films import BrowserPage, browser_films
    from core.experiments.pixel_films import server_films
    from core.humans.pixel import decode_frames, find_inset
    from core.policy.controller import ExpertController
    from core.render.filmer import mp4_bytes
    from core.render.state_clip import StateRecorder, decode_state_clip
    from core.sim.scene import Scene
    from core.tasks import candidates_for

    phi = float(candidates_for("push").values[4])
    ctl = ExpertController()
    state = PreferenceSimulator(StateRecorder(), lambda _t: ctl).film("push", phi, phi, 7)
    moved = decode_state_clip(state.clip.data).header["overrides"]["site"]  # type: ignore[union-attr]
    assert str(Scene("push").target_site) in moved, "this world leaves the target in place"

    def target_xy(mp4: bytes) -> tuple[float, float]:
        frames = decode_frames(mp4)
        box = find_inset(frames)
        assert box is not None
        x = box.crop(frames)[0].astype(np.int16)
        r, g, b = x[..., 0], x[..., 1], x[..., 2]
        ys, xs = np.nonzero((g > 150) & (g > r + 60) & (g > b + 60))
        assert ys.size >= 3, "no target in the inset"
        return float(xs.mean()), float(ys.mean())

    with BrowserPage() as page, browser_films(ctl, page) as page_films, server_films(ctl) as egl:
        drawn = target_xy(mp4_bytes(page_films.film("push", phi, phi, 7).clip))
        want = target_xy(mp4_bytes(egl.film("push", phi, phi, 7).clip))
    assert np.hypot(drawn[0] - want[0], drawn[1] - want[1]) <= 2.0, (drawn, want)
