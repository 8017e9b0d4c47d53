"""Idempotent joins: a client's join key finds the session its first join made.

A join whose reply is lost is retried with the same key and gets the same session and
token instead of a second, orphaned session. The key is as secret as the token (it
fetches it), so the store keeps neither: the key as a domain-separated SHA-256 (the
lookup, unique within a study; keys are random, so no salt, as for tokens) and the
token sealed under the key (XOR with a SHAKE-256 stream of the key and the study), so
only a client that holds the key can read the token back.
"""

from __future__ import annotations

import hashlib
import hmac

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.models import Participant, StudySession

_LOOKUP = b"coachlab/join-key/lookup\0"
_SEAL = b"coachlab/join-key/seal\0"


class JoinKeyClash(Exception):
    """The join key was used for a join with different details (409)."""


def key_hash(study_id: str, key: str) -> str:
    """The stored lookup of `key` (hex, 64 characters)."""
    return hashlib.sha256(_LOOKUP + study_id.encode() + b"\0" + key.encode()).hexdigest()


def _xor_stream(study_id: str, key: str, data: bytes) -> bytes:
    """`data` XOR a SHAKE-256 stream of (study, key): its own inverse."""
    stream = hashlib.shake_256(_SEAL + study_id.encode() + b"\0" + key.encode()).digest(len(data))
    return bytes(a ^ b for a, b in zip(data, stream, strict=True))


def seal(study_id: str, key: str, token: str) -> str:
    """`token` sealed under `key` (hex)."""
    return _xor_stream(study_id, key, token.encode()).hex()


def unseal(study_id: str, key: str, sealed: str) -> str:
    """The token `seal` sealed under `key` (under another key: noise)."""
    return _xor_stream(study_id, key, bytes.fromhex(sealed)).decode(errors="replace")


def find(
    db: Session, study_id: str, key: str, external_id: str | None
) -> tuple[StudySession, str] | None:
    """The session joined with `key` in study `study_id` and its token, or None. Raises
    JoinKeyClash when that join named another `external_id`."""
    row = db.execute(
        select(StudySession, Participant.external_id)
        .join(Participant, Participant.id == StudySession.participant_id)
        .where(
            StudySession.study_id == study_id,
            StudySession.join_key_hash == key_hash(study_id, key),
        )
    ).first()
    if row is None:
        return None
    session, first_external_id = row
    if not hmac.compare_digest(str(first_external_id), str(external_id)):
        raise JoinKeyClash(
            "this join key was already used to join with another external_id; "
            "send a fresh key for a new join"
        )
    assert session.join_token_sealed is not None, f"session {session.id} has no sealed token"
    return session, unseal(study_id, key, session.join_token_sealed)
