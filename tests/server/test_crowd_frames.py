"""MTurk shows an ExternalQuestion in a frame: only the participant page may be framed,
only by the origins the operator names, and by none unless they do."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.settings import Settings
from tests.support.server import TOKEN

MTURK = ["https://worker.mturk.com", "https://workersandbox.mturk.com"]


def test_no_page_is_framed_by_default(client: TestClient) -> None:
    for path in ("/join/abc", "/dashboard", "/"):
        r = client.get(path)
        assert r.headers["x-frame-options"] == "DENY"
        assert "frame-ancestors 'none'" in r.headers["content-security-policy"]


def test_the_join_page_only_is_framed_by_the_named_origins(
    settings: Settings, factory: sessionmaker[Session]
) -> None:
    framed = settings.model_copy(update={"frame_ancestors": MTURK})
    with TestClient(create_app(framed, factory)) as c:
        page = c.get("/join/abc")
        assert page.status_code == 200
        assert "x-frame-options" not in page.headers
        csp = page.headers["content-security-policy"]
        assert f"frame-ancestors {' '.join(MTURK)}" in csp and "'none'" in csp  # object-src
        assert "frame-ancestors 'none'" not in csp
        for other in ("/dashboard", "/api/v1/health"):
            r = c.get(other)
            assert r.headers["x-frame-options"] == "DENY", other
            assert "frame-ancestors 'none'" in r.headers["content-security-policy"]


@pytest.mark.parametrize(
    "bad", ["http://worker.mturk.com", "https://x.com; script-src *", "*", "https://a b"]
)
def test_frame_ancestors_are_plain_https_origins(bad: str) -> None:
    with pytest.raises(ValidationError):
        Settings(environment="test", frame_ancestors=[bad], researcher_token=TOKEN)
