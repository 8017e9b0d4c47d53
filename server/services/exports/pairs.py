"""Pairwise preferences, the shape imitation's `PreferenceDataset` holds: (fragment 1,
fragment 2, probability that 1 is preferred).

Only what the models learned from: answers to 'learn' queries of sessions that were not
screened out. A choice among N clips gives N - 1 pairs (the chosen clip first, 1.0); a
tie gives every pair at 0.5; "can't tell" gives none.
"""

from __future__ import annotations

import itertools
from typing import Any

import pyarrow as pa
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Answer, Query, StudySession
from server.statuses import AnswerKind, QueryKind, QueryRole, SessionStatus

PAIRS = pa.schema(
    [
        pa.field("session_id", pa.string()),
        pa.field("query_id", pa.string()),
        pa.field("answer_id", pa.string()),
        pa.field("clip1_id", pa.string()),
        pa.field("clip2_id", pa.string()),
        pa.field("preference", pa.float32()),
    ]
)


def preference_pairs(db: Session, s: StudySession) -> list[dict[str, Any]]:
    if s.status == SessionStatus.SCREENED_OUT:
        return []
    answered = db.execute(
        select(Answer, Query)
        .join(Query, Query.id == Answer.query_id)
        .where(
            Answer.session_id == s.id,
            Query.kind == QueryKind.PREFERENCE,
            Query.role == QueryRole.LEARN,
        )
        .order_by(Query.seq)
    ).all()
    out = []
    for a, q in answered:
        ids = [c.id for c in q.clips]
        if a.kind == AnswerKind.CHOICE and a.choice is not None:
            chosen = ids[a.choice]
            found = [(chosen, other, 1.0) for other in ids if other != chosen]
        elif a.kind == AnswerKind.TIE:
            found = [(x, y, 0.5) for x, y in itertools.combinations(ids, 2)]
        else:
            found = []
        for one, two, p in found:
            out.append(
                {
                    "session_id": s.id,
                    "query_id": q.id,
                    "answer_id": a.client_id,
                    "clip1_id": one,
                    "clip2_id": two,
                    "preference": p,
                }
            )
    return out
