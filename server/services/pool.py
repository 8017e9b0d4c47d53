"""A study's pool of sessions made ahead of any participant, their first queries prepared.

A study with `speed.pool_size` N keeps N unclaimed sessions (`StudySession.pooled`):
each is made exactly as a join makes one (its seed, its hidden true φ, the init jobs
that plan and render its first queries), so a join that claims one hands out a session
whose first query is usually ready, and the pool is topped up in the same transaction
(the refill is prepared `REFILL_DELAY_S` later, after the burst that emptied the pool).
Sessions are claimed oldest first, so a seeded study's n-th session keeps the n-th seed.
Work for pooled sessions ranks behind work for participants (`jobs.claim`,
`jobs.claim_render`): preparing the pool never delays someone who waits.
"""

from __future__ import annotations

import secrets
from datetime import timedelta

import numpy as np
from sqlalchemy import Integer, cast, func, select, update
from sqlalchemy.orm import Session

from server.models import Clip, Job, Participant, Query, Study, StudySession, utcnow
from server.payloads import InitJob, SessionState
from server.schemas import PoolPublic, StudyConfig
from server.security import hash_token, new_token
from server.services import jobs
from server.services.job_keys import JobKey
from server.services.streams import kinds
from server.services.studies import candidate_values, study_config
from server.statuses import CONTROLLER_PENDING, JobOp, QueryStatus, update_worker


def draw_truth(db: Session, study: Study, cfg: StudyConfig) -> tuple[int, float | None]:
    """The next session's seed (from (seed, n) for a seeded study) and hidden true φ."""
    if cfg.seed is None:
        seed = secrets.randbits(31)
    else:
        n = db.scalar(select(func.count()).where(StudySession.study_id == study.id)) or 0
        seed = int(np.random.default_rng([cfg.seed, n]).integers(2**31 - 1))
    values = candidate_values(cfg)
    rng = np.random.default_rng([seed, 7])
    rule = cfg.true_phi
    if rule.kind == "fixed":
        true_phi: float | None = rule.value
    elif rule.kind == "candidates":
        true_phi = values[int(rng.integers(len(values)))]
    elif cfg.mode == "feedback":
        true_phi = None  # feedback steps are filmed on core's default desk
    else:
        # Drawn from the continuous range Φ covers, as core's experiments do (Φ stays the
        # candidate set the clips show).
        true_phi = float(rng.uniform(min(values), max(values)))
    return seed, true_phi


def new_session(db: Session, study: Study, cfg: StudyConfig, pooled: bool = False) -> StudySession:
    """A session of `study` with its participant row, its init jobs enqueued; its token
    is a throwaway until a join hands it out (`claim`)."""
    seed, true_phi = draw_truth(db, study, cfg)
    participant = Participant(study_id=study.id)
    db.add(participant)
    db.flush()
    session = StudySession(
        study_id=study.id,
        participant_id=participant.id,
        token_hash=hash_token(new_token()),
        seed=seed,
        true_phi=true_phi,
        controller=CONTROLLER_PENDING,
        state=SessionState.fresh().dump(),
        pooled=pooled,
    )
    db.add(session)
    db.flush()
    for kind in kinds(cfg.mode):
        key = JobKey.stream_init(kind, session.id)
        jobs.enqueue(db, update_worker(kind), session.id, key, InitJob(op=JobOp.INIT).dump())
    return session


def claim(db: Session, study: Study) -> StudySession | None:
    """The study's oldest pooled session, now a participant's (None: the pool is empty).
    Its clock starts at the claim: `created_at` is when the participant joined."""
    session = db.scalar(
        select(StudySession)
        .where(StudySession.study_id == study.id, StudySession.pooled.is_(True))
        .order_by(StudySession.created_at, StudySession.id)
        .limit(1)
        .with_for_update(skip_locked=True)
    )
    if session is None:
        return None
    now = utcnow()
    session.pooled = False
    session.created_at = now
    participant = db.get(Participant, session.participant_id)
    assert participant is not None
    participant.created_at = now
    # A refill not prepared yet is someone's now: its jobs wait no longer.
    db.execute(
        update(Job)
        .where(Job.session_id == session.id, Job.error.is_(None), Job.retry_at.is_not(None))
        .values(retry_at=None)
    )
    return session


REFILL_DELAY_S = 20.0
"""How long after a join the session that refills the pool waits to be prepared: a burst
of joins empties the pool, and its participants' first answers come before the refill."""


def top_up(db: Session, study: Study, cfg: StudyConfig | None = None, delay_s: float = 0.0) -> int:
    """Make pooled sessions until the study has `speed.pool_size`, their jobs not claimed
    for `delay_s`; how many were made."""
    cfg = cfg or study_config(study)
    have = db.scalar(
        select(func.count()).where(StudySession.study_id == study.id, StudySession.pooled.is_(True))
    )
    missing = max(0, cfg.speed.pool_size - int(have or 0))
    not_before = utcnow() + timedelta(seconds=delay_s)
    for _ in range(missing):
        session = new_session(db, study, cfg, pooled=True)
        if delay_s > 0:
            db.execute(update(Job).where(Job.session_id == session.id).values(retry_at=not_before))
    return missing


def state(db: Session, study: Study) -> PoolPublic:
    """How many sessions wait in `study`'s pool, how many of them are ready, and how
    many of the study's preference clips the clip cache gave."""
    pooled = select(StudySession.id).where(
        StudySession.study_id == study.id, StudySession.pooled.is_(True)
    )
    n = db.scalar(select(func.count()).select_from(pooled.subquery())) or 0
    ready = (
        db.scalar(
            select(func.count(func.distinct(Query.session_id))).where(
                Query.session_id.in_(pooled), Query.seq == 0, Query.status == QueryStatus.READY
            )
        )
        or 0
    )
    clips, cached = cache_stats(db, study.id)
    return PoolPublic(
        size=study_config(study).speed.pool_size,
        pooled=int(n),
        ready=int(ready),
        clips=clips,
        cached_clips=cached,
        clip_cache_hit_rate=round(cached / clips, 4) if clips else None,
    )


def cache_stats(db: Session, study_id: str) -> tuple[int, int]:
    """(preference clips of `study_id`'s sessions, of which taken from the clip cache)."""
    row = db.execute(
        select(func.count(), func.coalesce(func.sum(cast(Clip.cached, Integer)), 0))
        .select_from(Clip)
        .join(Query, Query.id == Clip.query_id)
        .join(StudySession, StudySession.id == Query.session_id)
        .where(StudySession.study_id == study_id, Clip.candidate_index.is_not(None))
    ).one()
    return int(row[0]), int(row[1])
