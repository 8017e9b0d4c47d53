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


def test_restarts_healthchecks_gpu_profile_and_host_mode() -> None:
    """Every service restarts and has a healthcheck; the gpu profile's render worker asks
    for an NVIDIA GPU; the host-network override covers every service and publishes
    nothing (docs/deploy.md)."""
    yaml = pytest.importorskip("yaml", reason="PyYAML is needed to parse docker-compose.yml")
    services = _load()["services"]
    for name, svc in services.items():
        assert svc["restart"] == "unless-stopped", name
        assert svc["healthcheck"]["test"], name
        assert "ports" not in svc, f"{name}: ports belong in docker-compose.override.yml"
    assert "/api/v1/health" in " ".join(services["server"]["healthcheck"]["test"])
    gpu = services["worker-render-gpu"]
    assert gpu["profiles"] == ["gpu"]
    assert gpu["command"] == ["coachlab", "worker", "render"]
    assert gpu["environment"]["MUJOCO_GL"] == "egl"
    (device,) = gpu["deploy"]["resources"]["reservations"]["devices"]
    assert device["driver"] == "nvidia" and device["capabilities"] == ["gpu"]
    root = COMPOSE.parent
    published = yaml.safe_load((root / "docker-compose.override.yml").read_text())
    assert published["services"]["server"]["ports"]
    host = yaml.safe_load((root / "docker-compose.host.yml").read_text())["services"]
    assert set(host) == set(services)
    for name, svc in host.items():
        assert svc["network_mode"] == "host", name
        assert "ports" not in svc, name
        if name != "postgres":
            assert "@127.0.0.1:" in svc["environment"]["COACHLAB_DATABASE_URL"], name
    example = (root / ".env.example").read_text()
    for key in ("POSTGRES_PASSWORD=", "COACHLAB_RESEARCHER_TOKEN="):
        assert f"\n{key}\n" in example, key
