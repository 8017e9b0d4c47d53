"""JSON Lines: one answer a line (`rows.export_rows`)."""

from __future__ import annotations

import json
from collections.abc import Iterator

from sqlalchemy.orm import Session, sessionmaker

from server.services.exports.rows import export_rows


def export_jsonl(factory: sessionmaker[Session], study_id: str) -> Iterator[bytes]:
    for row in export_rows(factory, study_id):
        yield (json.dumps(row) + "\n").encode()
