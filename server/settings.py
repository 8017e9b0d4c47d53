"""One `Settings` object for the server and the workers (env prefix COACHLAB_)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal, Self

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_RESEARCHER_TOKEN = "changethis"
"""Accepted only with environment=development (and printed by `coachlab serve`)."""

Environment = Literal["development", "test", "production"]


class Settings(BaseSettings):
    """Everything configurable, read from COACHLAB_* environment variables (or a .env file)."""

    model_config = SettingsConfigDict(
        env_prefix="COACHLAB_", env_file=".env", env_ignore_empty=True, extra="ignore"
    )

    environment: Environment = "development"
    database_url: str = "sqlite:///data/coachlab.db"
    """SQLAlchemy URL; SQLite runs in WAL mode, PostgreSQL (postgresql+psycopg://...) scales."""
    data_dir: Path = Path("data")
    clips_dir: Path | None = None
    """Content-addressed clip store; default data_dir/clips."""
    models_dir: Path | None = None
    """Pretrained checkpoints (π_actual, SI); default: core's `models/` (or COACHLAB_MODELS_DIR)."""
    researcher_token: str = DEFAULT_RESEARCHER_TOKEN
    """Bearer token of the bootstrap researcher; hashed at rest."""
    host: str = "127.0.0.1"
    port: int = 8000
    cors_origins: list[str] = Field(default_factory=list)
    """Origins allowed by CORS; empty (closed) by default. Never with credentials."""
    max_body_bytes: int = Field(default=64 * 1024, ge=1024)
    """Largest request body accepted; larger ones get 413 before any handler runs."""
    hsts_seconds: int = Field(default=0, ge=0)
    """Strict-Transport-Security max-age on every response (0: off; set it behind TLS)."""
    render_width: int = 320
    render_height: int = 240
    worker_poll_s: float = 0.02
    """How often an idle worker looks for a job."""
    job_lease_s: float = Field(default=60.0, gt=0)
    """A claimed render job whose worker vanished (no heartbeat) is re-claimable after this
    long; a live worker renews its lease every lease/3 s."""
    retry_after_s: int = 1
    """Retry-After (s) on a 202 'rendering' reply to GET next."""

    @model_validator(mode="after")
    def _refuse_default_secrets(self) -> Self:
        if self.environment != "development" and self.researcher_token == DEFAULT_RESEARCHER_TOKEN:
            raise ValueError(
                "COACHLAB_RESEARCHER_TOKEN still has its default value "
                f"{DEFAULT_RESEARCHER_TOKEN!r}: set a secret for environment={self.environment!r}"
            )
        if len(self.researcher_token) < 8:
            raise ValueError("COACHLAB_RESEARCHER_TOKEN must be at least 8 characters")
        return self

    @property
    def clip_root(self) -> Path:
        return self.clips_dir if self.clips_dir is not None else self.data_dir / "clips"

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (tests build their own `Settings` and pass them in)."""
    return Settings()
