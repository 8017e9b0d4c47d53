"""docker-compose.yml: server, one worker per kind and PostgreSQL, wired to one database."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

COMPOSE = Path(__file__).resolve().parents[2] / "docker-compose.yml"


def _load() -> dict[str, Any]:
    yaml = pytest.importorskip("yaml", reason="PyYAML is needed to parse docker-compose.yml")
    data: dict[str, Any] = yaml.safe_load(COMPOSE.read_text())
    return data


def test_services_commands_volumes_env() -> None:
    doc = _load()
    services = doc["services"]
    assert {"postgres", "server", "worker-render", "worker-coach", "worker-sysid"} <= set(services)
    assert services["postgres"]["image"].startswith("postgres:15")
    assert services["server"]["command"][:2] == ["coachlab", "serve"]
    assert "--no-workers" in services["server"]["command"]
    for kind in ("render", "coach", "sysid"):
        assert services[f"worker-{kind}"]["command"] == ["coachlab", "worker", kind]
    urls = set()
    for name in ("server", "worker-render", "worker-coach", "worker-sysid"):
        env = services[name]["environment"]
        assert env["COACHLAB_ENVIRONMENT"] == "production"
        assert "COACHLAB_RESEARCHER_TOKEN" in env
        urls.add(env["COACHLAB_DATABASE_URL"])
    assert len(urls) == 1 and next(iter(urls)).startswith("postgresql")
    assert "@postgres:5432/" in next(iter(urls))
    # The server and the render worker share the content-addressed clip volume.
    for name in ("server", "worker-render"):
        assert any(v.startswith("clips:") for v in services[name]["volumes"])
    assert any(v.startswith("pgdata:") for v in services["postgres"]["volumes"])
    assert {"pgdata", "clips", "models"} <= set(doc["volumes"])
