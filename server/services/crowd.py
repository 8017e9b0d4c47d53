"""Crowd-platform participants (Prolific, MTurk): who a recruited participant is, whether
they may start or resume the study, and where a session ends.

Identity. The platform's participant id (PROLIFIC_PID, workerId) is stored as an
HMAC-SHA256 under the study's own random salt (`Study.id_salt`, never exported), so the
same person has unrelated ids in two studies and a leaked export cannot be joined to
the platform's records without the store; in clear only where the study asks
(`crowd.store_clear_ids`). One participant row per platform id and study (a unique
index), which is what refuses a second start.

Resuming. A join with a platform id whose session is still active resumes that session
only if it names the same submission (SESSION_ID, assignmentId), which the platform
hands to that participant alone; it gets a fresh token, and the session's earlier token
stops working (its hash is replaced), so two tabs never share a session and whoever
held the old token is cut off. The join key of the first join is dropped with it (or
replaced by this join's), because the token it sealed is void. The store keeps tokens
and join keys hashed as before (`server.services.join_keys`).
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from urllib.parse import quote

from sqlalchemy import select
from sqlalchemy.orm import Session, object_session

from server.models import Participant, Study, StudySession, utcnow
from server.payloads import SessionState
from server.schemas import (
    CompletionPublic,
    CrowdConfig,
    DeclineRequest,
    JoinRequest,
    Recruitment,
    StudyConfig,
)
from server.security import hash_token, new_token
from server.services import join_keys, questionnaire
from server.services.limits import JoinRefused
from server.statuses import CONTROLLER_PENDING, SessionStatus

PLATFORM_NAMES = {"prolific": "Prolific", "mturk": "MTurk"}
_ID_DOMAIN = b"coachlab/platform-id\0"


def platform_id_hash(study: Study, platform: str, platform_id: str) -> str:
    """HMAC-SHA256 (hex) of a platform's participant id under the study's salt."""
    assert study.id_salt, f"study {study.id} has no id salt"
    message = _ID_DOMAIN + platform.encode() + b"\0" + platform_id.encode()
    return hmac.new(bytes.fromhex(study.id_salt), message, hashlib.sha256).hexdigest()


def participant_fields(study: Study, cfg: StudyConfig, r: Recruitment | None) -> dict[str, str]:
    """The Participant columns a join with recruitment parameters `r` fills in."""
    if r is None:
        return {}
    out = {
        "platform": r.platform,
        "platform_id_hash": platform_id_hash(study, r.platform, r.participant_id),
        "platform_session_id": r.session_id,
    }
    if r.study_id is not None:
        out["platform_study_id"] = r.study_id
    if cfg.crowd is not None and cfg.crowd.store_clear_ids:
        out["platform_id"] = r.participant_id
    return out


@dataclass(frozen=True)
class Resumed:
    session: StudySession
    token: str


def _check_recruitment(cfg: StudyConfig, r: Recruitment | None) -> None:
    if cfg.crowd is None:
        return
    name = PLATFORM_NAMES[cfg.crowd.platform]
    if r is None:
        raise JoinRefused(
            403, f"this study takes participants from {name}: open it from the link on {name}"
        )
    if r.platform != cfg.crowd.platform:
        raise JoinRefused(
            422, f"recruitment.platform {r.platform!r} is not this study's platform ({name})"
        )


def _known(db: Session, study: Study, r: Recruitment) -> Participant | None:
    return db.scalar(
        select(Participant)
        .where(
            Participant.study_id == study.id,
            Participant.platform_id_hash == platform_id_hash(study, r.platform, r.participant_id),
        )
        .with_for_update()
    )


def _last_session(db: Session, participant: Participant) -> StudySession | None:
    return db.scalar(
        select(StudySession)
        .where(StudySession.participant_id == participant.id)
        .order_by(StudySession.created_at.desc())
        .limit(1)
        .with_for_update()
    )


def _refuse_again(participant: Participant, session: StudySession | None) -> None:
    """403 for a participant who has already been through the study."""
    name = PLATFORM_NAMES.get(participant.platform or "", "platform")
    if participant.declined_at is not None:
        raise JoinRefused(403, f"this {name} participant declined consent for this study")
    if session is None or session.status == SessionStatus.COMPLETE:
        raise JoinRefused(403, f"this {name} participant has already completed this study")
    if session.status != SessionStatus.ACTIVE:
        raise JoinRefused(
            403, f"this {name} participant has already taken part in this study (screened out)"
        )


def admit(db: Session, study: Study, cfg: StudyConfig, body: JoinRequest) -> Resumed | None:
    """None: `body` may start a new session. Resumed: the participant's active session,
    with a fresh token. JoinRefused: a crowd study without (or with another platform's)
    recruitment parameters, a participant who completed, was screened out of or declined
    the study (403), or one whose active session came from another submission (409)."""
    r = body.recruitment
    _check_recruitment(cfg, r)
    if r is None:
        return None
    participant = _known(db, study, r)
    if participant is None:
        return None
    session = _last_session(db, participant)
    _refuse_again(participant, session)
    assert session is not None
    if not hmac.compare_digest(participant.platform_session_id or "", r.session_id):
        raise JoinRefused(
            409,
            "this participant already has an active session of this study, started from "
            "another submission; continue in that one",
        )
    token = new_token()
    session.token_hash = hash_token(token)
    if body.join_key is not None:
        session.join_key_hash = join_keys.key_hash(study.id, body.join_key)
        session.join_token_sealed = join_keys.seal(study.id, body.join_key, token)
    else:
        session.join_key_hash = session.join_token_sealed = None
    db.flush()
    return Resumed(session, token)


PLATFORM_QUERY = {
    "prolific": "?PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}"
    "&SESSION_ID={{%SESSION_ID%}}",
    "mturk": "",  # an ExternalQuestion's URL: MTurk appends workerId, assignmentId, hitId
}


def platform_link(study_id: str, cfg: StudyConfig) -> str | None:
    """The participant page's path to paste into the platform's study settings."""
    if cfg.crowd is None:
        return None
    return f"/join/{study_id}{PLATFORM_QUERY[cfg.crowd.platform]}"


def completion_url(crowd: CrowdConfig, code: str, assignment_id: str | None) -> str:
    return crowd.url_template.format(
        code=quote(code, safe=""), assignment_id=quote(assignment_id or "", safe="")
    )


def ending(session: StudySession, cfg: StudyConfig) -> CompletionPublic:
    """The one mapping from a session's status to its code and URL. Active: none yet.
    Complete with its questionnaire unanswered: none yet either (the page asks it first).
    Complete: a crowd study's completion code and URL, else the session's own random
    code. Screened out: a crowd study's screen-out code and URL, else nothing."""
    status = SessionStatus(session.status)
    none = CompletionPublic(status=status, completion_code=None, completion_url=None)
    if status == SessionStatus.ACTIVE:
        return none
    if questionnaire.pending(session, cfg):
        return none.model_copy(update={"questionnaire_pending": True})
    crowd = cfg.crowd
    if crowd is None:
        if status != SessionStatus.COMPLETE:
            return none
        return CompletionPublic(
            status=status, completion_code=session.completion_code, completion_url=None
        )
    code = crowd.completion_code if status == SessionStatus.COMPLETE else crowd.screen_out_code
    assignment = None
    if "{assignment_id}" in crowd.url_template:
        db = object_session(session)
        participant = db.get(Participant, session.participant_id) if db is not None else None
        assignment = participant.platform_session_id if participant is not None else None
    return CompletionPublic(
        status=status, completion_code=code, completion_url=completion_url(crowd, code, assignment)
    )


def decline(db: Session, study: Study, cfg: StudyConfig, body: DeclineRequest) -> CompletionPublic:
    """Record a participant who declined consent: a participant row and a session that is
    screened out from the start (no jobs: nothing renders, nobody holds its token), so the
    platform id cannot start the study later and the page gets the screen-out code. A
    repeated decline gets the same answer; a participant already in the study, 403/409."""
    r = body.recruitment
    _check_recruitment(cfg, r)
    if r is not None:
        participant = _known(db, study, r)
        if participant is not None:
            session = _last_session(db, participant)
            if participant.declined_at is not None and session is not None:
                return ending(session, cfg)
            _refuse_again(participant, session)
            raise JoinRefused(409, "this participant has already started this study")
    now = utcnow()
    participant = Participant(
        study_id=study.id,
        external_id=body.external_id,
        declined_at=now,
        **participant_fields(study, cfg, r),
    )
    db.add(participant)
    db.flush()
    session = StudySession(
        study_id=study.id,
        participant_id=participant.id,
        token_hash=hash_token(new_token()),  # never handed out
        status=SessionStatus.SCREENED_OUT,
        seed=0,
        true_phi=None,
        controller=CONTROLLER_PENDING,
        state=SessionState.fresh().dump(),
        completed_at=now,
    )
    db.add(session)
    db.flush()
    return ending(session, cfg)
