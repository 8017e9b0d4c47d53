"""Insets: a close second view in the corner, per camera preset; a labelled force band."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core.envs import WipeEnv
from core.render.camera import CAMERA_PRESETS, Inset, camera_inset
from core.render.overlay import INSET_BORDER, draw_force_bar
from core.render.renderer import INSET_MARGIN, ClipRenderer


def test_each_query_kind_has_its_inset() -> None:
    side, push, desk = (camera_inset(name) for name in ("side", "push", "desk"))
    assert side is not None and side.shadow and side.anchor == "tool"
    assert push is not None and push.xray and push.anchor == "target"
    assert desk is not None and desk.xray and desk.anchor == "fixed"
    assert camera_inset("top") is None and camera_inset("side_cam") is None
    assert CAMERA_PRESETS["side"].inset is side and side.size(320) == (116, 88)
    with pytest.raises(ValueError, match="inset width"):
        Inset("tool", (0.0, 0.0, 0.0), 0.2, 90.0, -10.0, width=0.9)


def test_the_inset_is_drawn_in_the_corner_only(tmp_path: Path, wipe_env: WipeEnv) -> None:
    wipe_env.reset(seed=0, options={"start": (0.45, 0.0), "goal": (0.45, 0.0)})
    with_inset = ClipRenderer(tmp_path, force_bar=False)
    plain = ClipRenderer(tmp_path, force_bar=False, insets=False)
    try:
        a = with_inset.frame(wipe_env.scene, camera="side")
        b = plain.frame(wipe_env.scene, camera="side")
        assert with_inset.settings()["insets"] and not plain.settings()["insets"]
        assert with_inset.key_for("x") != plain.key_for("x")  # cached clips keep apart
    finally:
        with_inset.close()
        plain.close()
    w, h = 116, 88
    m = INSET_MARGIN
    changed = np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 0
    assert changed[: m + h + 2, : m + w + 2].mean() > 0.5
    assert not changed[m + h + 2 :, :].any() and not changed[:, m + w + 2 :].any()
    assert (a[m - 2, m : m + w] == INSET_BORDER).all()  # the amber frame
    # The close view is not a copy of the corner of the wide one.
    assert np.abs(a[m : m + h, m : m + w].astype(int) - b[m : m + h, m : m + w]).mean() > 20


def test_the_force_band_is_labelled() -> None:
    frame = np.zeros((240, 320, 3), np.uint8)
    draw_force_bar(frame, 10.0, nominal=8.3)
    bar = frame[:, 304:315]
    # Green backdrop over the safe band only (rows of 1 N .. 60 N), above the fill.
    band = (bar[:, :, 1] > bar[:, :, 0] + 20) & (bar[:, :, 1] < 120)
    assert band.any(axis=1).sum() > 60
    labels = frame[:, 260:300]
    # The three labels: white "1 N", red "60 N", cyan "aim", left of the bar.
    white = (labels > 180).all(axis=2)
    red = (labels[:, :, 0] > 180) & (labels[:, :, 1] < 120)
    cyan = (labels[:, :, 2] > 180) & (labels[:, :, 0] < 120)
    assert white.sum() > 5 and red.sum() > 5 and cyan.sum() > 5
    # Each label sits beside its mark: the 60 N one highest, then "aim", then 1 N.
    rows = [int(np.nonzero(m)[0].mean()) for m in (red, cyan, white)]
    assert rows == sorted(rows)
