"""CSV: one answer a row (`rows.export_rows`), safe to open in a spreadsheet."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from server.services.exports.rows import EXPORT_COLUMNS, export_rows

FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
"""What makes a spreadsheet read a cell as a formula (OWASP, CSV injection)."""


def csv_cell(value: Any) -> Any:
    """One CSV cell: lists and dicts as JSON; a text cell that a spreadsheet would run as
    a formula gets a leading single quote (OWASP's neutralisation). Numbers stay numbers
    (-1 is a feedback value, not a formula)."""
    if isinstance(value, list | dict):
        value = json.dumps(value)
    if isinstance(value, str) and value.startswith(FORMULA_PREFIXES):
        return "'" + value
    return value


def export_csv(factory: sessionmaker[Session], study_id: str) -> Iterator[bytes]:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=EXPORT_COLUMNS)
    writer.writeheader()
    yield buf.getvalue().encode()
    for row in export_rows(factory, study_id):
        buf.seek(0)
        buf.truncate()
        writer.writerow({k: csv_cell(v) for k, v in row.items()})
        yield buf.getvalue().encode()
