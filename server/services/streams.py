"""How a session's queries are ordered: one stream per kind, interleaved in mode 'both'."""

from __future__ import annotations

from typing import Literal

Kind = Literal["feedback", "preference"]


def kinds(mode: str) -> tuple[Kind, ...]:
    if mode == "feedback":
        return ("feedback",)
    if mode == "preference":
        return ("preference",)
    return ("feedback", "preference")


def seq_of(mode: str, kind: Kind, index: int) -> int:
    """Global position of the `index`-th query of `kind`."""
    if mode == "both":
        return 2 * index + (0 if kind == "feedback" else 1)
    return index


def stream_budget(mode: str, kind: Kind, budget: int) -> int:
    """How many queries of `kind` a session with `budget` queries holds."""
    if mode != "both":
        return budget if kind in kinds(mode) else 0
    return (budget + 1) // 2 if kind == "feedback" else budget // 2
