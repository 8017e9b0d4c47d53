"""Job dedupe keys: one typed value per kind of job, rendered to the string the store keeps.

A job is enqueued once per key (`server.services.jobs.enqueue`), so the key names the
work exactly. The string forms are the ones every stored job row already carries:

=====================  =====================================  ==========================
kind                   string                                 the job
=====================  =====================================  ==========================
``FEEDBACK_AHEAD``     ``fb:<session>:<seq>``                 render a step's likeliest
                                                              branch before the answer
``FEEDBACK_BRANCH``    ``fb:<session>:<seq>:<move>``          render the branch an
                                                              update asked for
``FEEDBACK_MORE``      ``fbspec:<session>:<seq>:<n>``         the n-th continuation of a
                                                              render-ahead job
``PREFERENCE_CLIP``    ``pref:<query>:<position>``            render one preference clip
``STREAM_INIT``        ``init:<stream>:<session>``            a session's first model
                                                              version of a stream
``ANSWER``             ``answer:<answer id>``                 apply one answer's update
=====================  =====================================  ==========================

Session and query ids hold no ':'; an answer id may (it is the rest of its key).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum

from server.statuses import QueryKind

_NUMBER = re.compile(r"0|[1-9][0-9]*")


class KeyKind(StrEnum):
    """What a job key names (the first column of the module docstring's table)."""

    FEEDBACK_AHEAD = "feedback_ahead"
    FEEDBACK_BRANCH = "feedback_branch"
    FEEDBACK_MORE = "feedback_more"
    PREFERENCE_CLIP = "preference_clip"
    STREAM_INIT = "stream_init"
    ANSWER = "answer"


_FORMAT = {
    KeyKind.FEEDBACK_AHEAD: "fb:{k.id}:{k.seq}",
    KeyKind.FEEDBACK_BRANCH: "fb:{k.id}:{k.seq}:{k.number}",
    KeyKind.FEEDBACK_MORE: "fbspec:{k.id}:{k.seq}:{k.number}",
    KeyKind.PREFERENCE_CLIP: "pref:{k.id}:{k.number}",
    KeyKind.STREAM_INIT: "init:{k.stream}:{k.id}",
    KeyKind.ANSWER: "answer:{k.id}",
}
"""The stored string of each kind of key (the table in the module docstring)."""


@dataclass(frozen=True)
class JobKey:
    """A job's dedupe key. Build one with a constructor below, never with the fields."""

    kind: KeyKind
    id: str
    """The session (feedback, init), the query (preference clip) or the answer id."""
    seq: int | None = None
    """Feedback: the step's position in the session."""
    number: int | None = None
    """FEEDBACK_BRANCH: the move; FEEDBACK_MORE: the continuation; PREFERENCE_CLIP: the
    clip's position."""
    stream: QueryKind | None = None
    """STREAM_INIT: which stream's first version."""

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def feedback_ahead(cls, session_id: str, seq: int) -> JobKey:
        """Render step `seq`'s likeliest branch ahead of the answer that decides it."""
        return cls(KeyKind.FEEDBACK_AHEAD, _id(session_id), seq=_count(seq))

    @classmethod
    def feedback_branch(cls, session_id: str, seq: int, move: int) -> JobKey:
        """Render the branch `move` of step `seq`, which an update has picked."""
        return cls(KeyKind.FEEDBACK_BRANCH, _id(session_id), seq=_count(seq), number=_count(move))

    @classmethod
    def feedback_more(cls, session_id: str, seq: int, n: int) -> JobKey:
        """The `n`-th continuation of a render-ahead job (its next likeliest branch)."""
        return cls(KeyKind.FEEDBACK_MORE, _id(session_id), seq=_count(seq), number=_count(n))

    @classmethod
    def preference_clip(cls, query_id: str, position: int) -> JobKey:
        return cls(KeyKind.PREFERENCE_CLIP, _id(query_id), number=_count(position))

    @classmethod
    def stream_init(cls, stream: QueryKind, session_id: str) -> JobKey:
        return cls(KeyKind.STREAM_INIT, _id(session_id), stream=QueryKind(stream))

    @classmethod
    def answer(cls, answer_id: str) -> JobKey:
        if not answer_id:
            raise ValueError("an answer key needs an answer id")
        return cls(KeyKind.ANSWER, answer_id)

    # -- the stored string --------------------------------------------------------------
    def render(self) -> str:
        """The string the store keeps (`Job.dedupe_key`)."""
        return _FORMAT[self.kind].format(k=self)

    def __str__(self) -> str:
        return self.render()

    @classmethod
    def parse(cls, key: str) -> JobKey:
        """The key `key` renders from; ValueError naming `key` when it is none."""
        try:
            out = _parse(key)
        except ValueError as err:
            raise ValueError(f"not a job key: {key!r} ({err})") from None
        if out.render() != key:  # e.g. a number with a leading zero
            raise ValueError(f"not a job key: {key!r} (not in canonical form)")
        return out

    # -- what the key says --------------------------------------------------------------
    @property
    def speculative(self) -> bool:
        """A render job that only guesses (ahead of the answer that decides its step);
        every other job is needed by someone."""
        return self.kind in (KeyKind.FEEDBACK_AHEAD, KeyKind.FEEDBACK_MORE)

    @property
    def session_id(self) -> str | None:
        """The session, where the key names it (not for preference clips and answers)."""
        named = self.kind not in (KeyKind.PREFERENCE_CLIP, KeyKind.ANSWER)
        return self.id if named else None

    @property
    def query_id(self) -> str | None:
        return self.id if self.kind is KeyKind.PREFERENCE_CLIP else None

    @property
    def answer_id(self) -> str | None:
        return self.id if self.kind is KeyKind.ANSWER else None

    @property
    def move(self) -> int | None:
        return self.number if self.kind is KeyKind.FEEDBACK_BRANCH else None

    @property
    def position(self) -> int | None:
        return self.number if self.kind is KeyKind.PREFERENCE_CLIP else None

    def lead(self, answered: int, pref_seq: dict[str, int]) -> int | None:
        """How many queries ahead of its participant this render job's query is (0: the one
        they are waiting for now), given their answered count and the seq of preference
        queries by id; None when neither the key nor `pref_seq` says."""
        if self.seq is not None:
            return self.seq - answered
        if self.query_id is not None and self.query_id in pref_seq:
            return pref_seq[self.query_id] - answered
        return None


def _id(value: str) -> str:
    if not value or ":" in value:
        raise ValueError(f"an id in a job key is non-empty and holds no ':', got {value!r}")
    return value


def _count(value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"a number in a job key is an int >= 0, got {value!r}")
    return value


def _number(text: str) -> int:
    if not _NUMBER.fullmatch(text):
        raise ValueError(f"{text!r} is not a number")
    return int(text)


def _parse(key: str) -> JobKey:
    head, sep, rest = key.partition(":")
    if not sep:
        raise ValueError("no ':'")
    if head == "answer":
        return JobKey.answer(rest)
    parts = rest.split(":")
    if head == "init" and len(parts) == 2:
        return JobKey.stream_init(QueryKind(parts[0]), parts[1])
    if head == "pref" and len(parts) == 2:
        return JobKey.preference_clip(parts[0], _number(parts[1]))
    if head == "fb" and len(parts) == 2:
        return JobKey.feedback_ahead(parts[0], _number(parts[1]))
    if head == "fb" and len(parts) == 3:
        return JobKey.feedback_branch(parts[0], _number(parts[1]), _number(parts[2]))
    if head == "fbspec" and len(parts) == 3:
        return JobKey.feedback_more(parts[0], _number(parts[1]), _number(parts[2]))
    raise ValueError(f"no job key has the form {head!r} with {len(parts)} fields")
