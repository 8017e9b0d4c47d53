"""Path parameters: refused when they hold what no store keeps, shortened when echoed.

Every `/api/v1` route takes its ids as path parameters, so one router dependency checks
them all (a route added later included) before any handler looks one up: a control
character (NUL included) is a 422 naming the parameter on SQLite and PostgreSQL alike,
where PostgreSQL would fail the lookup itself (a text value cannot hold NUL).
"""

from __future__ import annotations

from fastapi import Request
from fastapi.exceptions import RequestValidationError

from server.schemas import unstorable_char

SHOWN_CHARS = 64
"""At most this many characters of a client's value go back in an error message."""


def shown(value: str) -> str:
    """`value` quoted for an error message, cut to SHOWN_CHARS characters with an ellipsis:
    a 10,000-character name is not sent back whole."""
    if len(value) > SHOWN_CHARS:
        return repr(value[:SHOWN_CHARS]) + "…"
    return repr(value)


async def check_path_params(request: Request) -> None:
    """422 (FastAPI's validation shape, `loc` = ['path', name]) for a path parameter
    holding a control character or a lone surrogate."""
    errors = []
    for name, value in request.path_params.items():
        bad = unstorable_char(value) if isinstance(value, str) else None
        if bad is not None:
            errors.append(
                {
                    "loc": ("path", name),
                    "msg": f"{name} must not contain control characters "
                    f"(U+{ord(bad[1]):04X} at position {bad[0]})",
                    "type": "control_characters",
                }
            )
    if errors:
        raise RequestValidationError(errors)
