from __future__ import annotations

import pytest
from pydantic import ValidationError

from server.settings import DEFAULT_RESEARCHER_TOKEN, Settings


def test_defaults_are_development_sqlite_wal() -> None:
    s = Settings(_env_file=None)  # type: ignore[call-arg]
    assert s.environment == "development"
    assert s.database_url == "sqlite:///data/coachlab.db"
    assert s.researcher_token == DEFAULT_RESEARCHER_TOKEN
    assert s.clip_root.as_posix() == "data/clips"


@pytest.mark.parametrize("env", ["production", "test"])
def test_default_secret_refused_outside_development(env: str) -> None:
    with pytest.raises(ValidationError, match="COACHLAB_RESEARCHER_TOKEN"):
        Settings(environment=env, _env_file=None)  # type: ignore[call-arg, arg-type]


def test_env_prefix(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COACHLAB_ENVIRONMENT", "production")
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", "a-long-secret-token")
    monkeypatch.setenv("COACHLAB_DATABASE_URL", "postgresql+psycopg://u:p@db/coachlab")
    s = Settings(_env_file=None)  # type: ignore[call-arg]
    assert s.environment == "production" and not s.is_sqlite
