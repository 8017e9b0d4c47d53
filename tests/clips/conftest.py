"""Shared, session-scoped clip fixtures: warm renderers at the paper's and the server's rates."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from core.clips import worker_renderer
from core.render.renderer import ClipRenderer


@pytest.fixture(scope="session")
def renderer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ClipRenderer]:
    """A 20 fps renderer: one frame per 20 Hz tick (`tick_stride() == 1`)."""
    r = ClipRenderer(tmp_path_factory.mktemp("clips"))
    yield r
    r.close()


@pytest.fixture(scope="session")
def worker(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ClipRenderer]:
    """The render worker's renderer (10 fps: a frame every second tick), small frames."""
    r = worker_renderer(tmp_path_factory.mktemp("worker-clips"), 160, 120)
    yield r
    r.close()
