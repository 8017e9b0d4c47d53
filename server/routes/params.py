"""Path parameters: refused when they hold what no store keeps, shortened when echoed.

Every `/api/v1` path parameter is a `PathText`: a control character (NUL included) is a
422 naming the parameter on SQLite and PostgreSQL alike, where PostgreSQL would fail the
lookup itself (a text value cannot hold NUL). FastAPI checks it after the route's
dependencies, so a request without its token still gets 401 first.
`tests/server/test_hostile_inputs.py` fails for a path parameter of another type.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator

from server.schemas import no_control_characters

PathText = Annotated[str, AfterValidator(no_control_characters)]
"""A path parameter: any text without control characters or lone surrogates."""

SHOWN_CHARS = 64
"""At most this many characters of a client's value go back in an error message."""


def shown(value: str) -> str:
    """`value` quoted for an error message, cut to SHOWN_CHARS characters with an ellipsis:
    a 10,000-character name is not sent back whole."""
    if len(value) > SHOWN_CHARS:
        return repr(value[:SHOWN_CHARS]) + "…"
    return repr(value)
