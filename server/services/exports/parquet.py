"""Parquet: one file per entity table (`tables`), the sessions' answer quality
(`quality`), `schema.json` beside them, and for the `imitation` format the pairwise
preferences (`pairs`).

Written one session at a time, each session read in a short transaction of its own
(as the JSON Lines stream is), so a long export never holds SQLite's writer lock.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import zipfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload, sessionmaker, undefer

from core.tasks import TASKS
from server.models import Query, Study, StudySession
from server.services.exports.fragments import CLIP_EXTRAS, clip_extras
from server.services.exports.pairs import PAIRS, preference_pairs
from server.services.exports.quality import QUALITY, quality_rows
from server.services.exports.rows import session_ids
from server.services.exports.tables import ExportTable, export_tables, left_out

SCHEMA_VERSION = 1
PAIRS_TABLE = "preference_pairs"
QUALITY_TABLE = "session_quality"


class _Tables:
    """One open ParquetWriter per table under `out`, each with its fixed schema."""

    def __init__(self, out: Path, schemas: dict[str, pa.Schema]) -> None:
        self.out, self.schemas = out, schemas
        self.counts = dict.fromkeys(schemas, 0)
        self._writers = {
            name: pq.ParquetWriter(out / f"{name}.parquet", schema)
            for name, schema in schemas.items()
        }

    def write(self, name: str, rows: list[dict[str, Any]]) -> None:
        if rows:
            self._writers[name].write_table(pa.Table.from_pylist(rows, self.schemas[name]))
            self.counts[name] += len(rows)

    def close(self) -> None:
        for w in self._writers.values():
            w.close()


def _schema(t: ExportTable) -> pa.Schema:
    if t.name != "clips":
        return t.schema()
    return pa.schema([*t.schema(), *CLIP_EXTRAS])


def write_parquet(
    factory: sessionmaker[Session], study_id: str, out: Path, pairs: bool = False
) -> dict[str, int]:
    """Write the study's tables under `out` (created); returns rows per table."""
    out.mkdir(parents=True, exist_ok=True)
    tables = export_tables()
    schemas = {t.name: _schema(t) for t in tables}
    if pairs:
        schemas[PAIRS_TABLE] = PAIRS
    schemas[QUALITY_TABLE] = QUALITY
    sink = _Tables(out, schemas)
    try:
        with factory() as db:
            for t in tables:
                if not t.per_session:
                    sink.write(t.name, list(t.rows(db, study_id, None)))
            db.rollback()
        ids = session_ids(factory, study_id)
        for sid in ids:
            with factory() as db:
                _write_session(db, sink, tables, study_id, sid, pairs)
                db.rollback()
        with factory() as db:
            study = db.get(Study, study_id)
            assert study is not None
            rows, agreement = quality_rows(db, study, set(ids))
            sink.write(QUALITY_TABLE, rows)
            db.rollback()
    finally:
        sink.close()
    _write_schema(out, study_id, schemas, sink.counts, agreement)
    return sink.counts


def _write_session(
    db: Session, sink: _Tables, tables: list[ExportTable], study_id: str, sid: str, pairs: bool
) -> None:
    s = db.get(StudySession, sid)
    assert s is not None
    queries = db.scalars(
        select(Query)
        .where(Query.session_id == sid)
        .options(undefer(Query.slices), selectinload(Query.clips))
    ).all()
    extras: dict[str, dict[str, Any]] = {}
    for q in queries:
        extras.update(clip_extras(s, q))
    for t in tables:
        if not t.per_session:
            continue
        rows = list(t.rows(db, study_id, sid))
        if t.name == "clips":
            rows = [{**r, **extras[r["id"]]} for r in rows]
        sink.write(t.name, rows)
    if pairs:
        sink.write(PAIRS_TABLE, preference_pairs(db, s))


def _write_schema(
    out: Path,
    study_id: str,
    schemas: dict[str, pa.Schema],
    counts: dict[str, int],
    agreement: dict[str, Any],
) -> None:
    doc = {
        "format": "coachlab-parquet",
        "version": SCHEMA_VERSION,
        "study_id": study_id,
        "exported_at": datetime.now(UTC).isoformat(),
        "tables": {
            name: {
                "file": f"{name}.parquet",
                "rows": counts[name],
                "columns": {f.name: str(f.type) for f in schema},
            }
            for name, schema in schemas.items()
        },
        "agreement": agreement,
        "fragment_fields": {task: list(spec.slice_fields) for task, spec in TASKS.items()},
        "left_out": left_out(),
    }
    (out / "schema.json").write_text(json.dumps(doc, indent=2) + "\n")


def parquet_zip(factory: sessionmaker[Session], study_id: str) -> Path:
    """A ZIP of the study's tables and schema.json, in a fresh temporary folder (the
    caller removes the ZIP's parent). Stored, not deflated: Parquet is compressed."""
    tmp = Path(tempfile.mkdtemp(prefix="coachlab-export-"))
    try:
        tables = tmp / "tables"
        write_parquet(factory, study_id, tables)
        dest = tmp / f"study-{study_id}-parquet.zip"
        with zipfile.ZipFile(dest, "w", zipfile.ZIP_STORED) as z:
            for f in sorted(tables.iterdir()):
                z.write(f, f.name)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest
