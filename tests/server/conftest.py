"""A fresh SQLite file per test, migrated; the app in a TestClient; workers run inline."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.bootstrap import bootstrap, migrate
from server.db import make_engine, make_session_factory
from server.settings import Settings
from server.workers.runner import Worker

TOKEN = "test-researcher-token"


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(
        environment="test",
        database_url=f"sqlite:///{tmp_path / 'coachlab.db'}",
        data_dir=tmp_path / "data",
        models_dir=tmp_path / "models",
        researcher_token=TOKEN,
    )


@pytest.fixture
def factory(settings: Settings) -> sessionmaker[Session]:
    migrate(settings)
    f = make_session_factory(make_engine(settings))
    bootstrap(settings, f, demo=False)
    return f


@pytest.fixture
def client(settings: Settings, factory: sessionmaker[Session]) -> Iterator[TestClient]:
    with TestClient(create_app(settings, factory)) as c:
        yield c


@pytest.fixture
def researcher() -> dict[str, str]:
    return {"Authorization": f"Bearer {TOKEN}"}


class Workers:
    """One worker of each kind, pumped by the test until no job is left."""

    def __init__(self, settings: Settings, factory: sessionmaker[Session]) -> None:
        self.workers = [Worker(k, settings, factory) for k in ("coach", "sysid", "render")]
        for w in self.workers:
            w._setup()

    def drain(self, limit: int = 200) -> int:
        n = 0
        while n < limit:
            busy = [w.run_once() for w in self.workers]
            if not any(busy):
                return n
            n += 1
        raise AssertionError("workers did not go idle")


@pytest.fixture
def workers(settings: Settings, factory: sessionmaker[Session]) -> Workers:
    return Workers(settings, factory)


def feedback_study(**over: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "fb",
        "task": "wipe",
        "mode": "feedback",
        "grid_rows": 2,
        "grid_cols": 2,
        "episode_steps": 4,
        "budget": 3,
        "coach_alpha": 1.0,
    }
    return {**body, **over}


def preference_study(**over: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "pref",
        "task": "wipe",
        "mode": "preference",
        "budget": 2,
        "clip_ticks": 10,
        "true_phi": {"kind": "fixed", "value": 0.84},
        "sampling": "uniform",
    }
    return {**body, **over}
