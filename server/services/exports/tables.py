"""The Parquet tables of a study, derived from the store's models so that new columns and
tables flow into the export without a change here, secrets left out.

A table is exported when it belongs to a study: the `studies` row itself, `sessions`,
and every table with a `session_id`, `query_id`, `study_id` or `participant_id` column
(scoped through it). Column types map to Arrow types; JSON documents become JSON text
(with secret-looking keys dropped), so a table's schema does not depend on its rows.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pyarrow as pa
from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    DateTime,
    Float,
    Integer,
    LargeBinary,
    Select,
    String,
    select,
)
from sqlalchemy import Table as SqlTable
from sqlalchemy.orm import Session

from server.models import Base, Participant, Query, StudySession

SECRET = re.compile(r"hash|seal|salt|secret|token|password", re.IGNORECASE)
"""Names of what never leaves the store: token and join-key hashes, sealed tokens,
per-study salts (`sha256`, a clip file's content address, is not one of them)."""
NOT_SECRET = frozenset({"sha256"})
LEFT_OUT_TABLES = frozenset({"researchers", "jobs", "alembic_version"})
"""Accounts and the work queue: not study data."""
LEFT_OUT_COLUMNS = {
    ("queries", "slices"): "re-exported per clip as the clips table's fragment arrays",
    ("model_versions", "weights"): "torch checkpoint bytes: large, and only torch reads them",
}
ORDER = ("created_at", "received_at", "seq", "branch", "position", "number")
"""Columns that order a table's rows (those it has, in this order, then its key)."""


def is_secret(name: str) -> bool:
    return name not in NOT_SECRET and SECRET.search(name) is not None


def arrow_type(column: Column[Any]) -> pa.DataType:
    t = column.type
    if isinstance(t, JSON | String):
        return pa.string()
    if isinstance(t, Boolean):
        return pa.bool_()
    if isinstance(t, Integer):
        return pa.int64()
    if isinstance(t, Float):
        return pa.float64()
    if isinstance(t, LargeBinary):
        return pa.binary()
    if isinstance(t, DateTime) or isinstance(getattr(t, "impl", None), DateTime):
        return pa.timestamp("us", tz="UTC")
    return pa.string()


def without_secrets(doc: Any) -> Any:
    """A JSON document with every secret-looking key removed, at any depth."""
    if isinstance(doc, dict):
        return {k: without_secrets(v) for k, v in doc.items() if not is_secret(str(k))}
    if isinstance(doc, list):
        return [without_secrets(v) for v in doc]
    return doc


@dataclass(frozen=True)
class ExportTable:
    """One store table as exported: its kept columns and how its rows belong to a study."""

    table: SqlTable
    columns: tuple[Column[Any], ...]
    per_session: bool
    """Read one session at a time (else once for the whole study)."""

    @property
    def name(self) -> str:
        return self.table.name

    def schema(self) -> pa.Schema:
        return pa.schema([pa.field(c.name, arrow_type(c)) for c in self.columns])

    def select_for(self, study_id: str, session_id: str | None) -> Select[Any]:
        cols = self.table.c
        stmt = select(*self.columns)
        if self.name == "studies":
            stmt = stmt.where(cols.id == study_id)
        elif self.name == "sessions":
            stmt = stmt.where(cols.id == session_id)
        elif "session_id" in cols:
            stmt = stmt.where(cols.session_id == session_id)
        elif "query_id" in cols:
            queries = select(Query.id).where(Query.session_id == session_id)
            stmt = stmt.where(cols.query_id.in_(queries))
        elif self.name == "participants":
            # Not those a pooled session holds for a join that has not come yet.
            pooled = select(StudySession.participant_id).where(StudySession.pooled.is_(True))
            stmt = stmt.where(cols.study_id == study_id, cols.id.not_in(pooled))
        elif "study_id" in cols:
            stmt = stmt.where(cols.study_id == study_id)
        else:
            people = select(Participant.id).where(Participant.study_id == study_id)
            stmt = stmt.where(cols.participant_id.in_(people))
        order = [cols[n] for n in ORDER if n in cols] + list(self.table.primary_key.columns)
        return stmt.order_by(*order)

    def rows(self, db: Session, study_id: str, session_id: str | None) -> Iterator[dict[str, Any]]:
        json_cols = {c.name for c in self.columns if isinstance(c.type, JSON)}
        for row in db.execute(self.select_for(study_id, session_id)).mappings():
            yield {
                k: json.dumps(without_secrets(v)) if k in json_cols and v is not None else v
                for k, v in row.items()
            }


def _scoped(table: SqlTable) -> bool | None:
    """Whether `table` is read per session (True), once per study (False), or not at all."""
    cols = table.c
    if table.name in LEFT_OUT_TABLES:
        return None
    if table.name == "studies":
        return False
    if table.name == "sessions" or "session_id" in cols or "query_id" in cols:
        return True
    if "study_id" in cols or "participant_id" in cols:
        return False
    return None


def export_tables() -> list[ExportTable]:
    """Every exported table, in the store's dependency order."""
    out = []
    for table in Base.metadata.sorted_tables:
        scoped = _scoped(table)
        if scoped is None:
            continue
        kept = tuple(
            c
            for c in table.columns
            if not is_secret(c.name) and (table.name, c.name) not in LEFT_OUT_COLUMNS
        )
        out.append(ExportTable(table, kept, scoped))
    return out


def left_out() -> dict[str, str]:
    """What the export leaves out and why ("table" or "table.column" -> reason)."""
    out: dict[str, str] = {}
    for table in Base.metadata.sorted_tables:
        if _scoped(table) is None:
            out[table.name] = "not study data"
            continue
        for c in table.columns:
            if is_secret(c.name):
                out[f"{table.name}.{c.name}"] = "a secret"
            elif (table.name, c.name) in LEFT_OUT_COLUMNS:
                out[f"{table.name}.{c.name}"] = LEFT_OUT_COLUMNS[(table.name, c.name)]
    return out
