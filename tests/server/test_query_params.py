"""Undeclared query parameters are refused (400 naming what the route takes)."""

from __future__ import annotations

from fastapi.testclient import TestClient


def test_unknown_query_parameter_is_refused_with_the_names_the_route_takes(
    client: TestClient, researcher: dict[str, str]
) -> None:
    ok = client.get("/api/v1/health")
    assert ok.status_code == 200
    r = client.get("/api/v1/health?verbose=1")
    assert r.status_code == 400
    assert "'verbose'" in r.json()["detail"] and "takes: none" in r.json()["detail"]
    studies = client.get("/api/v1/studies", headers=researcher)
    assert studies.status_code == 200
    typo = client.get("/api/v1/session/next?wait=5", headers=researcher)
    assert typo.status_code == 400 and "wait_s" in typo.json()["detail"]


def test_unknown_query_parameter_names_are_not_echoed_raw(client: TestClient) -> None:
    long_name = "x" * 10_000
    r = client.get(f"/api/v1/health?{long_name}=1&a%00b=2")
    assert r.status_code == 400
    detail = r.json()["detail"]
    assert len(detail) < 300 and "x" * 65 not in detail  # cut to 64 characters
    assert "\x00" not in detail and "'a\\x00b'" in detail  # control characters escaped
