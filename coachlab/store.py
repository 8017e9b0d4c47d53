"""The configured database (the server's COACHLAB_* settings), for commands that read it
directly: migrated, and its engine disposed of afterwards."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from server.settings import Settings


@contextmanager
def configured_store() -> Iterator[tuple[Settings, sessionmaker[Session]]]:
    from server.bootstrap import migrate
    from server.db import make_engine, make_session_factory
    from server.settings import Settings

    settings = Settings()
    migrate(settings)
    engine = make_engine(settings)
    try:
        yield settings, make_session_factory(engine)
    finally:
        engine.dispose()
