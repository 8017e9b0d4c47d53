"""Abuse limits for public join links: join rates (per client address and in all) and a
study's capacity (sessions in all, active at once).

A join is what makes the server render (its first queries), so an anonymous client must
not be able to join without bound. The rates are token buckets held in the server
process (no store round trip, so a refused join costs microseconds and writes nothing);
with several server processes each has its own buckets. Capacity is counted in the
store, in the join's transaction, after the study row is locked (PostgreSQL; SQLite's
writer lock already admits one join at a time), so two racing joins cannot both take
the last place.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from server.models import Answer, Participant, Study, StudySession, utcnow
from server.schemas import StudyConfig
from server.settings import Settings
from server.statuses import SessionStatus


class JoinRefused(Exception):
    """A join the study cannot take: `status` is the HTTP status, `retry_after_s` (if any)
    the Retry-After header."""

    def __init__(self, status: int, reason: str, retry_after_s: int | None = None) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason
        self.retry_after_s = retry_after_s


@dataclass
class _Bucket:
    tokens: float
    at: float


class TokenBucket:
    """`burst` tokens, refilled at `per_minute` a minute, one bucket per key. Keys whose
    bucket is full again are forgotten, so memory stays bounded by the keys seen within
    one refill period (and by `max_keys`)."""

    def __init__(
        self,
        burst: int,
        per_minute: float,
        max_keys: int = 100_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.burst = float(burst)
        self.rate_s = per_minute / 60.0
        self.max_keys = max_keys
        self.clock = clock
        self._buckets: dict[str, _Bucket] = {}

    def _level(self, key: str, now: float) -> float:
        b = self._buckets.get(key)
        if b is None:
            return self.burst
        return min(self.burst, b.tokens + (now - b.at) * self.rate_s)

    def wait_s(self, key: str, now: float) -> float:
        """Seconds until `key` has a token (0: it has one now)."""
        level = self._level(key, now)
        return 0.0 if level >= 1.0 else (1.0 - level) / self.rate_s

    def take(self, key: str, now: float) -> None:
        self._buckets[key] = _Bucket(self._level(key, now) - 1.0, now)
        if len(self._buckets) > self.max_keys:
            self._forget_full(now)

    def _forget_full(self, now: float) -> None:
        for key in [k for k in self._buckets if self._level(k, now) >= self.burst]:
            del self._buckets[key]
        while len(self._buckets) > self.max_keys:  # all of them recent: oldest out
            del self._buckets[next(iter(self._buckets))]


class JoinLimiter:
    """One client address's joins and everyone's together; a join takes a token from
    both or from neither (a refused address does not drain the global bucket)."""

    GLOBAL = ""

    def __init__(self, settings: Settings, clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.per_address = TokenBucket(
            settings.join_burst_per_address, settings.join_per_minute_per_address, clock=clock
        )
        self.everyone = TokenBucket(
            settings.join_burst_global, settings.join_per_minute_global, clock=clock
        )
        self._lock = threading.Lock()

    def admit(self, address: str) -> None:
        """Take a join token for `address`, or raise JoinRefused(429) with Retry-After."""
        with self._lock:
            now = self.clock()
            mine = self.per_address.wait_s(address, now)
            everyone = self.everyone.wait_s(self.GLOBAL, now)
            if mine == 0.0 and everyone == 0.0:
                self.per_address.take(address, now)
                self.everyone.take(self.GLOBAL, now)
                return
        who = "from your address" if mine >= everyone else "to this server"
        wait = max(1, math.ceil(max(mine, everyone)))
        raise JoinRefused(429, f"too many joins {who}; try again in {wait} s", wait)


def check_capacity(db: Session, study: Study, cfg: StudyConfig) -> None:
    """Raise JoinRefused when `study` takes no more sessions: 403 when its max_sessions are
    spent (for good), 409 when max_concurrent sessions are active (for now): joined or
    answered within the last `idle_minutes`. Sessions of participants who declined
    consent, and pooled ones, count for neither."""
    limits = cfg.limits
    if limits.max_sessions is None and limits.max_concurrent is None:
        return
    db.execute(select(Study.id).where(Study.id == study.id).with_for_update())
    counted = (
        select(func.count())
        .select_from(StudySession)
        .join(Participant, Participant.id == StudySession.participant_id)
        .where(StudySession.held_in(study.id), Participant.declined_at.is_(None))
    )
    if limits.max_sessions is not None:
        n = db.scalar(counted) or 0
        if n >= limits.max_sessions:
            raise JoinRefused(403, f"study is full: it took all its {limits.max_sessions} sessions")
    if limits.max_concurrent is not None:
        since = utcnow() - timedelta(minutes=limits.idle_minutes)
        last_answer = (
            select(func.max(Answer.received_at))
            .where(Answer.session_id == StudySession.id)
            .scalar_subquery()
        )
        recent = or_(StudySession.created_at >= since, last_answer >= since)
        active = db.scalar(counted.where(StudySession.status == SessionStatus.ACTIVE, recent)) or 0
        if active >= limits.max_concurrent:
            raise JoinRefused(
                409,
                f"study is full right now: {active} sessions are active (at most "
                f"{limits.max_concurrent} at once); try again in a few minutes",
                60,
            )
