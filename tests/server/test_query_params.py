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
