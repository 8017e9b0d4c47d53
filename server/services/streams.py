"""How a session's queries are ordered: one stream per kind, interleaved in mode 'both'."""

from __future__ import annotations

from server.statuses import QueryKind

FEEDBACK, PREFERENCE = QueryKind.FEEDBACK, QueryKind.PREFERENCE


def kinds(mode: str) -> tuple[QueryKind, ...]:
    if mode == "feedback":
        return (FEEDBACK,)
    if mode == "preference":
        return (PREFERENCE,)
    return (FEEDBACK, PREFERENCE)


def seq_of(mode: str, kind: QueryKind, index: int) -> int:
    """Global position of the `index`-th query of `kind`."""
    if mode == "both":
        return 2 * index + (0 if kind == FEEDBACK else 1)
    return index


def stream_budget(mode: str, kind: QueryKind, budget: int) -> int:
    """How many queries of `kind` a session with `budget` queries holds."""
    if mode != "both":
        return budget if kind in kinds(mode) else 0
    return (budget + 1) // 2 if kind == FEEDBACK else budget // 2
