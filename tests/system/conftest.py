"""The server fixtures (`tests/support/server.py`) for the system tests: e2e, faults, fuzz."""

from tests.support.server import (  # noqa: F401  (fixtures pytest finds by name)
    client,
    database_url,
    factory,
    pg_server,
    researcher,
    settings,
    workers,
)
