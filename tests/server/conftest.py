"""The server fixtures (`tests/support/server.py`) for the tests of `server/`."""

from tests.support.server import (  # noqa: F401  (fixtures pytest finds by name)
    client,
    database_url,
    factory,
    pg_server,
    researcher,
    settings,
    workers,
)
