"""The server fixtures (`tests/support/server.py`) for the tests of `server/`."""

from tests.support.server import *  # noqa: F403  (pytest finds the fixtures by name)
