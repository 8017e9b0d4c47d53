"""Shared, session-scoped render fixtures: one env and one warm renderer for the suite."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from core.envs import WipeEnv
from core.planner.grid import GridSpec
from core.render.renderer import ClipRenderer


@pytest.fixture(scope="session")
def clip_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("clips")


@pytest.fixture(scope="session")
def renderer(clip_dir: Path) -> Iterator[ClipRenderer]:
    r = ClipRenderer(clip_dir)
    yield r
    r.close()


@pytest.fixture(scope="session")
def wipe_env() -> Iterator[WipeEnv]:
    env = WipeEnv(max_steps=10**6)
    yield env
    env.close()


@pytest.fixture(scope="session")
def grid() -> GridSpec:
    return GridSpec.for_desk(4, 4)
