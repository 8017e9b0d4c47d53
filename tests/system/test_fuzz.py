"""Schemathesis against the app's own OpenAPI schema: every operation, with the right
bearer token (participant for /session*, researcher otherwise); no 5xx, and every
response conforms to the schema (status, content type, headers, body)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

schemathesis = pytest.importorskip("schemathesis")
from fastapi.testclient import TestClient  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    allow_header_conformance,
    positive_data_acceptance,
)

from server.app import create_app  # noqa: E402
from server.bootstrap import bootstrap, migrate  # noqa: E402
from server.db import make_engine, make_session_factory  # noqa: E402
from server.settings import Settings  # noqa: E402
from tests.support.server import TOKEN, Workers, preference_study  # noqa: E402

EXCLUDED = [
    # A schema-valid study can still be one core cannot run (cross-field rules: feedback
    # needs task wipe, n_way <= |Φ|, ...): 422 with every reason is the intended answer.
    positive_data_acceptance,
    # Starlette's 405 lists only the methods of the matched route in Allow (GET and POST
    # /studies are two routes): framework behaviour, no schema or security impact.
    allow_header_conformance,
]
EXAMPLES = int(os.environ.get("COACHLAB_FUZZ_EXAMPLES", "12"))


_ROOT = tempfile.TemporaryDirectory(prefix="coachlab-fuzz-")
ROOT = Path(_ROOT.name)
SETTINGS = Settings(
    environment="test",
    database_url=f"sqlite:///{ROOT / 'fuzz.db'}",
    data_dir=ROOT / "data",
    models_dir=ROOT / "models",
    researcher_token=TOKEN,
)
migrate(SETTINGS)
ENGINE = make_engine(SETTINGS)
FACTORY = make_session_factory(ENGINE)
bootstrap(SETTINGS, FACTORY, demo=False)
APP = create_app(SETTINGS, FACTORY)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


class World:
    """A study with a participant whose first query is ready (so /session/* has data)."""

    def __init__(self) -> None:
        self.researcher = {"Authorization": f"Bearer {TOKEN}"}
        with TestClient(APP) as c:
            study = c.post("/api/v1/studies", json=preference_study(), headers=self.researcher)
            joined = c.post(f"/api/v1/studies/{study.json()['id']}/join", json={}).json()
            self.participant = {"Authorization": f"Bearer {joined['token']}"}
            Workers(SETTINGS, FACTORY).drain()
            assert c.get("/api/v1/session/next", headers=self.participant).status_code == 200

    def headers_for(self, path: str) -> dict[str, str]:
        mine = path == "/api/v1/session" or path.startswith("/api/v1/session/")
        return self.participant if mine else self.researcher


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    yield World()
    ENGINE.dispose()
    _ROOT.cleanup()


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_api_conforms_and_never_5xx(case: Any, world: World) -> None:
    case.call_and_validate(headers=world.headers_for(case.path), excluded_checks=EXCLUDED)
