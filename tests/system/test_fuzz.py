"""Schemathesis against the app's own OpenAPI schema: every operation, with the right
bearer token (participant for /session*, researcher otherwise); no 5xx, and every
response conforms to the schema (status, content type, headers, body).

Every operation runs on SQLite and on PostgreSQL (the stores differ in what they refuse:
PostgreSQL takes no NUL in text and no Infinity in JSON), with NUL and the rest of
Unicode allowed in generated strings."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

schemathesis = pytest.importorskip("schemathesis")
from fastapi import FastAPI  # noqa: E402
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
from tests.support.server import (  # noqa: E402
    BACKENDS,
    TOKEN,
    Workers,
    make_settings,
    pg_database,
    preference_study,
)

EXCLUDED = [
    # A schema-valid study can still be one core cannot run (cross-field rules: feedback
    # needs task wipe, n_way <= |Φ|, ...): 422 with every reason is the intended answer.
    positive_data_acceptance,
    # Starlette's 405 lists only the methods of the matched route in Allow (GET and POST
    # /studies are two routes): framework behaviour, no schema or security impact.
    allow_header_conformance,
]
EXAMPLES = int(os.environ.get("COACHLAB_FUZZ_EXAMPLES", "12"))


class Current:
    """The ASGI app Schemathesis calls: whichever backend's app the `world` fixture set."""

    def __init__(self, app: FastAPI) -> None:
        self.app = app

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        await self.app(scope, receive, send)


_SCHEMA_ROOT = tempfile.TemporaryDirectory(prefix="coachlab-fuzz-schema-")
# The schema is the same on every backend; this app only serves /openapi.json.
APP = Current(
    create_app(make_settings(Path(_SCHEMA_ROOT.name), f"sqlite:///{_SCHEMA_ROOT.name}/schema.db"))
)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
# Explicitly (they are the defaults): NUL bytes and any UTF-8 text in generated strings.
schema.config.generation.update(allow_x00=True, codec="utf-8")


class World:
    """A study with a participant whose first query is ready (so /session/* has data)."""

    def __init__(self, app: FastAPI, settings_: Settings, factory: Any) -> None:
        self.researcher = {"Authorization": f"Bearer {TOKEN}"}
        with TestClient(app) as c:
            study = c.post("/api/v1/studies", json=preference_study(), headers=self.researcher)
            joined = c.post(f"/api/v1/studies/{study.json()['id']}/join", json={}).json()
            self.participant = {"Authorization": f"Bearer {joined['token']}"}
            Workers(settings_, factory).drain()
            assert c.get("/api/v1/session/next", headers=self.participant).status_code == 200

    def headers_for(self, path: str) -> dict[str, str]:
        mine = path == "/api/v1/session" or path.startswith("/api/v1/session/")
        return self.participant if mine else self.researcher


@contextmanager
def _database(backend: str, root: Path, request: pytest.FixtureRequest) -> Iterator[str]:
    if backend == "sqlite":
        yield f"sqlite:///{root / 'fuzz.db'}"
        return
    databases = pg_database(request.getfixturevalue("pg_server"))
    url = next(databases)
    try:
        yield url
    finally:
        next(databases, None)  # drops the database


@pytest.fixture(scope="module", params=BACKENDS)
def world(request: pytest.FixtureRequest) -> Iterator[World]:
    with (
        tempfile.TemporaryDirectory(prefix="coachlab-fuzz-") as tmp,
        _database(request.param, Path(tmp), request) as url,
    ):
        cfg = make_settings(Path(tmp), url)
        migrate(cfg)
        engine = make_engine(cfg)
        factory = make_session_factory(engine)
        bootstrap(cfg, factory, demo=False)
        app = create_app(cfg, factory)
        APP.app = app
        try:
            yield World(app, cfg, factory)
        finally:
            engine.dispose()


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_api_conforms_and_never_5xx(case: Any, world: World) -> None:
    headers = world.headers_for(case.path)
    case.call_and_validate(headers=headers, excluded_checks=EXCLUDED)
    # The same request with a NUL in every string it carries: generation draws NUL only
    # now and then, and the strings that reach the store (a valid study's name, an id in
    # a path) are few, so each example is also sent with one (docs/hardening.md).
    if _add_nul(case):
        case.call_and_validate(headers=headers, excluded_checks=EXCLUDED)


def _nul(value: Any) -> Any:
    if isinstance(value, str):
        return value + "\x00"
    if isinstance(value, dict):
        return {k: _nul(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nul(v) for v in value]
    return value


def _add_nul(case: Any) -> bool:
    """Append a NUL to every string of `case` (path parameters come percent-encoded);
    False when it carries none."""
    before = (dict(case.path_parameters), dict(case.query), case.body)
    case.path_parameters = {
        k: v + "%00" if isinstance(v, str) else v for k, v in case.path_parameters.items()
    }
    case.query = _nul(case.query)
    if isinstance(case.body, dict | list | str):
        case.body = _nul(case.body)
    return (dict(case.path_parameters), dict(case.query), case.body) != before
