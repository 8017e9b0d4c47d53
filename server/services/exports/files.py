"""A study's export as files in a folder, in any format (what `coachlab export` writes)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from server.services.exports.csv_text import export_csv
from server.services.exports.jsonl import export_jsonl
from server.services.exports.parquet import write_parquet

FORMATS = ("parquet", "jsonl", "csv", "imitation")
"""imitation: the Parquet tables plus preference_pairs (`pairs`), which the standalone
adapter (interop/imitation_adapter.py) turns into imitation's PreferenceDataset."""


def _write_stream(chunks: Iterator[bytes], path: Path) -> dict[str, int]:
    lines = 0
    with path.open("wb") as f:
        for chunk in chunks:
            f.write(chunk)
            lines += chunk.count(b"\n")
    return {path.name: lines}


def write_export(
    factory: sessionmaker[Session], study_id: str, fmt: str, out: Path
) -> dict[str, int]:
    """Write the export under `out`; returns rows per file or table (CSV: with its header)."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt in ("parquet", "imitation"):
        return write_parquet(factory, study_id, out, pairs=fmt == "imitation")
    out.mkdir(parents=True, exist_ok=True)
    if fmt == "csv":
        return _write_stream(export_csv(factory, study_id), out / "answers.csv")
    return _write_stream(export_jsonl(factory, study_id), out / "answers.jsonl")
