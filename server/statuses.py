"""Every status and kind the store keeps in a string column, one StrEnum per family.

The values are the strings stored rows already hold: a member compares and hashes
equal to its value, so a row read back as a plain string matches its member.
"""

from __future__ import annotations

from enum import StrEnum


class QueryStatus(StrEnum):
    """`Query.status`. A feedback step is rendered ahead as one SPECULATIVE branch per
    possible move; the update that plans the step picks one (READY, or RENDERING while it
    is drawn) and DISCARDS the rest."""

    SPECULATIVE = "speculative"
    RENDERING = "rendering"
    READY = "ready"
    ANSWERED = "answered"
    DISCARDED = "discarded"


DECIDED = (QueryStatus.RENDERING, QueryStatus.READY, QueryStatus.ANSWERED)
"""Statuses of the branch an update picked for its step."""
SHOWN = (QueryStatus.READY, QueryStatus.ANSWERED)
"""Statuses of a query that is (or was) open to its participant."""


class QueryKind(StrEnum):
    """`Query.kind`: what is shown. Also the name of each query stream of a session."""

    FEEDBACK = "feedback"
    PREFERENCE = "preference"


class AnswerKind(StrEnum):
    """`Answer.kind`."""

    FEEDBACK = "feedback"
    CHOICE = "choice"
    TIE = "tie"
    CANT_TELL = "cant_tell"


class QueryRole(StrEnum):
    """`Query.role`: what an answer to the query is for. Only LEARN answers feed the
    models; the others are kept (and exported) but never enqueue an update."""

    LEARN = "learn"
    CATCH = "catch"
    """A query with a known answer (quality control)."""
    REPEAT = "repeat"
    """A query shown again for test-retest consistency."""
    PRACTICE = "practice"
    """A tutorial query with a known answer and feedback, not data."""


class SessionStatus(StrEnum):
    """`StudySession.status`."""

    ACTIVE = "active"
    COMPLETE = "complete"
    SCREENED_OUT = "screened_out"
    """Stopped by the study's quality rules (or declined consent): its answers stop
    feeding the models, and it ends on the study's screen-out code."""


class NextStatus(StrEnum):
    """What GET next reports: the next query is READY, still RENDERING, or the session is
    COMPLETE."""

    READY = "ready"
    RENDERING = "rendering"
    COMPLETE = "complete"


class JobKind(StrEnum):
    """`Job.kind`: which worker role does the job."""

    RENDER = "render"
    COACH = "coach"
    SYSID = "sysid"


class JobStatus(StrEnum):
    """`Job.status`."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class ClipFormat(StrEnum):
    """`Clip.format`: how a clip is stored and drawn."""

    MP4 = "mp4"
    STATE = "state"


class JobOp(StrEnum):
    """`Job.payload['op']`: what a job of its kind does."""

    INIT = "init"
    ANSWER = "answer"
    FEEDBACK = "feedback"
    PREFERENCE = "preference"


class ModelKind(StrEnum):
    """`ModelVersion.kind`: the COACH policy or the system-identification model."""

    COACH = "coach"
    SI = "si"


CONTROLLER_PENDING = "pending"
"""`StudySession.controller` until a render worker names the controller it runs."""


def update_worker(kind: str) -> JobKind:
    """The worker role that applies answers to (and plans) queries of `kind`."""
    return JobKind.COACH if kind == QueryKind.FEEDBACK else JobKind.SYSID
