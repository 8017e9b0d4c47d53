"""The server fixtures (`tests/support/server.py`) for the system tests: e2e, faults, fuzz."""

from tests.support.server import *  # noqa: F403  (pytest finds the fixtures by name)
