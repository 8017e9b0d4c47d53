"""The study's answer-quality view (`server.services.reliability`) as a table: one row per
session (ε with its interval, catch accuracy, median response time, ...), and the
study's agreement (Krippendorff's α) for schema.json.

The table's schema is read off `SessionQualityPublic`'s JSON schema, nested models
flattened with their field name as prefix (eps.mean -> eps_mean), so fields added to it
flow into the export.
"""

from __future__ import annotations

from typing import Any

import pyarrow as pa
from sqlalchemy.orm import Session

from server.models import Study
from server.schemas import SessionQualityPublic
from server.services.reliability import study_quality

ARROW = {
    "integer": pa.int64(),
    "number": pa.float64(),
    "string": pa.string(),
    "boolean": pa.bool_(),
}


def _fields(schema: dict[str, Any], defs: dict[str, Any], prefix: str = "") -> list[pa.Field]:
    out = []
    for name, prop in schema["properties"].items():
        ref = prop.get("$ref")
        if ref is not None:
            prop = defs[ref.rsplit("/", 1)[-1]]
            if "properties" in prop:
                out += _fields(prop, defs, f"{prefix}{name}_")
                continue
        kinds = [p.get("type") for p in prop.get("anyOf", [prop]) if p.get("type") != "null"]
        kind = kinds[0] if len(kinds) == 1 else None
        out.append(pa.field(prefix + name, ARROW.get(kind or "", pa.string())))
    return out


def _schema() -> pa.Schema:
    doc = SessionQualityPublic.model_json_schema()
    return pa.schema(_fields(doc, doc.get("$defs", {})))


QUALITY = _schema()


def _flat(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in doc.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}_"))
        else:
            out[prefix + k] = v
    return out


def quality_rows(
    db: Session, study: Study, session_ids: set[str]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The exported sessions' quality rows, and the study's agreement summary."""
    q = study_quality(db, study)
    rows = [_flat(s.model_dump(mode="json")) for s in q.sessions if s.session_id in session_ids]
    return rows, {"alpha": q.alpha, "alpha_units": q.alpha_units}
