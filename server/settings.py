"""One `Settings` object for the server and the workers (env prefix COACHLAB_)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal, Self

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_RESEARCHER_TOKEN = "changethis"
"""Accepted only with environment=development (and printed by `coachlab serve`)."""
SECRET_MIN_LENGTH = 32
SECRET_MIN_DISTINCT = 10
"""Outside development the operator's secret needs this many characters, this many of
them different ("password", "aaaa...", "abcabc..." are refused)."""
SECRET_RULE = (
    f"outside environment=development it must be at least {SECRET_MIN_LENGTH} characters "
    f"with at least {SECRET_MIN_DISTINCT} different ones, e.g. the output of "
    "`python -c 'import secrets; print(secrets.token_urlsafe(32))'`"
)


def secret_problem(secret: str, environment: str) -> str | None:
    """Why `secret` cannot be the researcher token in `environment` (None: it can). Says
    its length and the rule, never the secret itself."""
    if environment == "development":
        return None if len(secret) >= 8 else f"is {len(secret)} characters; the minimum is 8"
    if secret == DEFAULT_RESEARCHER_TOKEN:
        return f"still has its development default; {SECRET_RULE}"
    if len(secret) < SECRET_MIN_LENGTH:
        return f"is {len(secret)} characters; {SECRET_RULE}"
    if len(set(secret)) < SECRET_MIN_DISTINCT:
        return f"has only {len(set(secret))} different characters; {SECRET_RULE}"
    return None


Environment = Literal["development", "test", "production"]


class Settings(BaseSettings):
    """Everything configurable, read from COACHLAB_* environment variables (or a .env file)."""

    model_config = SettingsConfigDict(
        env_prefix="COACHLAB_",
        env_file=".env",
        env_ignore_empty=True,
        extra="ignore",
        hide_input_in_errors=True,  # a refused setting's error never repeats its value
    )

    environment: Environment = "development"
    database_url: str = ""
    """SQLAlchemy URL; SQLite runs in WAL mode, PostgreSQL (postgresql+psycopg://...) scales.
    Default: SQLite at data_dir/coachlab.db."""
    data_dir: Path = Path("data")
    """Where all state goes unless a setting says otherwise: the SQLite database and the
    clips. (Pretrained checkpoints are not state: see models_dir.)"""
    clips_dir: Path | None = None
    """Content-addressed clip store; default data_dir/clips."""
    models_dir: Path | None = None
    """Pretrained checkpoints (π_actual, SI); default: core's `models/` (or COACHLAB_MODELS_DIR).
    Not under data_dir on purpose: checkpoints are build artefacts that `coachlab
    pretrain` writes to core's `models/` and every deployment may share (docker-compose
    gives them their own volume), not state of one deployment."""
    researcher_token: str = DEFAULT_RESEARCHER_TOKEN
    """Bearer token of the bootstrap researcher, chosen by the operator: outside
    development 32+ characters, 10+ of them different (`secret_problem`); stored salted
    and slow (scrypt, `server/security.py`)."""
    host: str = "127.0.0.1"
    port: int = 8000
    cors_origins: list[str] = Field(default_factory=list)
    """Origins allowed by CORS; empty (closed) by default. Never with credentials."""
    max_body_bytes: int = Field(default=64 * 1024, ge=1024)
    """Largest request body accepted; larger ones get 413 before any handler runs."""
    hsts_seconds: int = Field(default=0, ge=0)
    """Strict-Transport-Security max-age on every response (0: off; set it behind TLS)."""
    sqlite_synchronous: Literal["FULL", "NORMAL"] = "FULL"
    """SQLite's `PRAGMA synchronous`. FULL (default): the WAL is fsynced at every commit,
    so an acknowledged answer survives a power loss or OS crash, not only a killed
    process. NORMAL: fsync at checkpoints only; an acknowledged answer survives a killed
    process but may be lost to a power cut (docs/hardening.md, Durability)."""
    render_width: int = 320
    render_height: int = 240
    worker_poll_s: float = 0.02
    """How often an idle worker looks for a job."""
    job_lease_s: float = Field(default=60.0, gt=0)
    """A claimed render job whose worker vanished (no heartbeat) is re-claimable after this
    long; a live worker renews its lease every lease/3 s."""
    retry_after_s: int = 1
    """Retry-After (s) on a 202 'rendering' reply to GET next."""
    # Join rate limits for public links (token buckets, per server process; a refused
    # join answers 429 with Retry-After before touching the store; docs/studies.md).
    join_burst_per_address: int = Field(default=30, ge=1)
    """Joins one client address may make at once."""
    join_per_minute_per_address: float = Field(default=30.0, gt=0)
    """Joins one client address may make per minute once its burst is spent."""
    join_burst_global: int = Field(default=300, ge=1)
    """Joins all clients together may make at once."""
    join_per_minute_global: float = Field(default=600.0, gt=0)
    """Joins all clients together may make per minute once the burst is spent."""
    frame_ancestors: list[
        Annotated[str, Field(pattern=r"^https://[A-Za-z0-9.-]+(:[0-9]{1,5})?$")]
    ] = Field(default_factory=list)
    """Origins that may show the participant page (/join/...) in a frame, e.g.
    ["https://worker.mturk.com", "https://workersandbox.mturk.com"] for MTurk's
    ExternalQuestion HITs; empty (default): no page may be framed."""

    @model_validator(mode="after")
    def _derive_default_paths(self) -> Self:
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'coachlab.db').as_posix()}"
        return self

    @model_validator(mode="after")
    def _refuse_weak_secrets(self) -> Self:
        problem = secret_problem(self.researcher_token, self.environment)
        if problem is not None:
            raise ValueError(
                f"COACHLAB_RESEARCHER_TOKEN {problem} (environment={self.environment!r})"
            )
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
