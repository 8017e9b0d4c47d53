from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from server.bootstrap import migrate
from server.db import sqlite_path
from server.settings import DEFAULT_RESEARCHER_TOKEN, Settings

STRONG = "Yx3-vQ9_tR2mK7pL0aZ8wE5nB1cD4fG6hJ"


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
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", STRONG)
    monkeypatch.setenv("COACHLAB_DATABASE_URL", "postgresql+psycopg://u:p@db/coachlab")
    s = Settings(_env_file=None)  # type: ignore[call-arg]
    assert s.environment == "production" and not s.is_sqlite


@pytest.mark.parametrize("env", ["production", "test"])
@pytest.mark.parametrize(
    ("secret", "why"),
    [
        ("password", "is 8 characters"),
        ("correct-horse-battery", "is 21 characters"),
        ("x" * 31 + "y", "has only 2 different characters"),
        ("abcabcabcabcabcabcabcabcabcabcabcabc", "has only 3 different characters"),
        ("0123456780123456780123456780123456", "has only 9 different characters"),
        (DEFAULT_RESEARCHER_TOKEN, "still has its development default"),
    ],
)
def test_weak_operator_secrets_refused_without_echoing_them(
    env: str, secret: str, why: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COACHLAB_ENVIRONMENT", env)
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", secret)
    with pytest.raises(ValidationError) as caught:
        Settings(_env_file=None)  # type: ignore[call-arg]
    text = str(caught.value)
    assert "COACHLAB_RESEARCHER_TOKEN" in text and why in text
    assert "at least 32 characters with at least 10 different ones" in text
    if secret != DEFAULT_RESEARCHER_TOKEN:
        assert secret not in text  # the value is never repeated (nor pydantic's input)
    assert "input_value" not in text


def test_strong_secret_accepted_outside_development() -> None:
    for env in ("production", "test"):
        s = Settings(environment=env, researcher_token=STRONG, _env_file=None)  # type: ignore[call-arg]
        assert s.researcher_token == STRONG


def test_development_keeps_its_default_and_refuses_tiny_tokens_quietly() -> None:
    assert Settings(_env_file=None).researcher_token == DEFAULT_RESEARCHER_TOKEN  # type: ignore[call-arg]
    with pytest.raises(ValidationError) as caught:
        Settings(researcher_token="hunter2", _env_file=None)  # type: ignore[call-arg]
    assert "is 7 characters" in str(caught.value) and "hunter2" not in str(caught.value)


def test_serve_start_up_error_names_the_rule_not_the_token(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from coachlab.cli import main

    monkeypatch.setenv("COACHLAB_ENVIRONMENT", "production")
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", "s3cr3t-pa55")
    assert main(["serve", "--no-pretrain", "--no-workers"]) == 2
    err = capsys.readouterr().err
    assert "COACHLAB_RESEARCHER_TOKEN is 11 characters" in err and "s3cr3t-pa55" not in err


def test_data_dir_alone_moves_the_database_and_the_clips(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("COACHLAB_DATABASE_URL", raising=False)
    monkeypatch.delenv("COACHLAB_CLIPS_DIR", raising=False)
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(tmp_path / "state"))
    s = Settings(_env_file=None)  # type: ignore[call-arg]
    assert s.database_url == f"sqlite:///{tmp_path / 'state' / 'coachlab.db'}"
    path = sqlite_path(s.database_url)
    assert path is not None and path.parent == tmp_path / "state"
    assert s.clip_root == tmp_path / "state" / "clips"
    migrate(s)  # the file really lands there
    assert (tmp_path / "state" / "coachlab.db").is_file()


def test_an_explicit_database_url_still_wins(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COACHLAB_DATA_DIR", str(tmp_path / "state"))
    monkeypatch.setenv("COACHLAB_DATABASE_URL", f"sqlite:///{tmp_path / 'elsewhere.db'}")
    assert Settings(_env_file=None).database_url.endswith("/elsewhere.db")  # type: ignore[call-arg]
    assert Settings(data_dir=Path("d"), _env_file=None).database_url.endswith("/elsewhere.db")  # type: ignore[call-arg]
    monkeypatch.delenv("COACHLAB_DATABASE_URL")
    assert Settings(data_dir=Path("d"), _env_file=None).database_url == "sqlite:///d/coachlab.db"  # type: ignore[call-arg]
