"""Preference queries planned one answer ahead (a study's `speed.preference_ahead`).

Without it the next preference query is planned by the update of the answer before it,
and a participant waits for that update and for its clips. With it, when query k is
planned, query k+1 is planned too (by the same SI version) and rendered while the
participant watches k; at answer k's update query k+1 is

- kept when it is ready already (or shown, even answered: the update may run after
  the participant moved on): shown at once, planned WITHOUT answer k (its
  `model_version_id`, exported as `planned_with_version`, says by which version);
- otherwise discarded and planned again with the model that includes answer k: the
  participant would wait for its clips either way (and clips it shares with the
  discarded one come from the clip cache).

So "the next query uses the model including the last answer" holds where it costs no
wait, and lags by one answer where keeping it saves one.
"""

from __future__ import annotations

from collections.abc import Callable

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import ModelVersion, Query, StudySession
from server.services.streams import seq_of
from server.services.studies import study_config
from server.statuses import QueryKind, QueryStatus

AHEAD_BRANCH = -2
"""`Query.branch` of a preference query planned ahead (others have -1): the one planned
again after the answer can sit beside it at the same seq."""

Propose = Callable[[Session, StudySession, ModelVersion, int], Query | None]


def _ahead(db: Session, session: StudySession, index: int) -> Query | None:
    seq = seq_of(study_config(session.study).mode, QueryKind.PREFERENCE, index)
    return db.scalar(
        select(Query)
        .where(
            Query.session_id == session.id,
            Query.seq == seq,
            Query.branch == AHEAD_BRANCH,
            Query.status != QueryStatus.DISCARDED,
        )
        .with_for_update()  # a render worker turning it ready waits, or is waited for
    )


def propose_next(
    db: Session, session: StudySession, mv: ModelVersion, index: int, propose: Propose
) -> None:
    """Preference query `index` planned by `mv` (unless a ready one planned ahead is
    kept), then, when the study plans ahead, query `index + 1` by `mv` as well."""
    if not study_config(session.study).speed.preference_ahead:
        propose(db, session, mv, index)
        return
    ahead = _ahead(db, session, index)
    if ahead is not None and ahead.status == QueryStatus.RENDERING:
        ahead.status = QueryStatus.DISCARDED  # not ready: plan it with this answer instead
        db.flush()
        ahead = None
    if ahead is None:
        propose(db, session, mv, index)
    nxt = propose(db, session, mv, index + 1)
    if nxt is not None:
        nxt.branch = AHEAD_BRANCH
        db.flush()
