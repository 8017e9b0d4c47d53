"""Crowd-platform studies (Prolific, MTurk) through the API, on SQLite and PostgreSQL:
hashed platform ids, one start per platform id, resuming with a fresh token, the
completion and screen-out codes and URLs, declining consent."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from fastapi.testclient import TestClient
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from server.models import Job, Participant, Study, StudySession
from server.schemas import CrowdConfig, StudyConfig
from server.services import crowd
from server.services.exports.parquet import write_parquet
from server.statuses import SessionStatus
from tests.support.server import Workers, feedback_study, post_answer

COMPLETE_URL = "https://app.prolific.com/submissions/complete?cc=C0MPLETE"


def crowd_study(
    client: TestClient, researcher: dict[str, str], platform: str = "prolific", **over: Any
) -> str:
    settings = {
        "platform": platform,
        "completion_code": "C0MPLETE",
        "screen_out_code": "SCREENED",
        **over.pop("crowd", {}),
    }
    body = feedback_study(budget=1, crowd=settings, **over)
    r = client.post("/api/v1/studies", json=body, headers=researcher)
    assert r.status_code == 201, r.text
    sid: str = r.json()["id"]
    return sid


def prolific(pid: str = "5f1c0ffee5f1c0ffee5f1c0f", submission: str = "sub-1") -> dict[str, Any]:
    return {
        "platform": "prolific",
        "participant_id": pid,
        "study_id": "prolific-study-9",
        "session_id": submission,
    }


def join(client: TestClient, study: str, recruitment: dict[str, Any] | None) -> Any:
    body = {} if recruitment is None else {"recruitment": recruitment}
    return client.post(f"/api/v1/studies/{study}/join", json=body)


def me(reply: Any) -> dict[str, str]:
    return {"Authorization": f"Bearer {reply.json()['token']}"}


def test_a_platform_id_is_stored_hashed_under_the_studys_salt(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session], tmp_path: Path
) -> None:
    hidden = crowd_study(client, researcher)
    clear = crowd_study(client, researcher, crowd={"store_clear_ids": True})
    pid = "5f1c0ffee5f1c0ffee5f1c0f"
    for study in (hidden, clear):
        assert join(client, study, prolific(pid)).status_code == 201
    with factory() as db:
        rows = {p.study_id: p for p in db.scalars(select(Participant))}
        salts = {s.id: s.id_salt for s in db.scalars(select(Study))}
    for study in (hidden, clear):
        salt = salts[study]
        assert salt is not None and len(bytes.fromhex(salt)) == 32
        message = b"coachlab/platform-id\0prolific\0" + pid.encode()
        want = hmac.new(bytes.fromhex(salt), message, hashlib.sha256).hexdigest()
        p = rows[study]
        assert (p.platform, p.platform_id_hash) == ("prolific", want)
        assert (p.platform_study_id, p.platform_session_id) == ("prolific-study-9", "sub-1")
    assert rows[hidden].platform_id is None and rows[clear].platform_id == pid
    # Two studies, two unrelated hashes for one person; the salt is never shown.
    assert rows[hidden].platform_id_hash != rows[clear].platform_id_hash
    for study in (hidden, clear):
        shown = client.get(f"/api/v1/studies/{study}", headers=researcher).text
        assert salts[study] not in shown
    with factory() as db:
        dump = repr(db.execute(text("SELECT * FROM participants WHERE platform_id IS NULL")).all())
    assert pid not in dump
    # The export keeps the platform's study and submission ids, never the salt or the hash.
    write_parquet(factory, hidden, tmp_path / "export")
    people = pq.read_table(tmp_path / "export" / "participants.parquet").to_pylist()
    assert [(p["platform"], p["platform_session_id"]) for p in people] == [("prolific", "sub-1")]
    assert "platform_id_hash" not in people[0]
    everything = b"".join(f.read_bytes() for f in (tmp_path / "export").iterdir())
    assert str(salts[hidden]).encode() not in everything
    assert str(rows[hidden].platform_id_hash).encode() not in everything


def test_a_crowd_study_takes_only_its_platforms_link(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = crowd_study(client, researcher)
    link = client.get(f"/api/v1/studies/{study}", headers=researcher).json()["platform_link"]
    assert link == (
        f"/join/{study}?PROLIFIC_PID={{{{%PROLIFIC_PID%}}}}&STUDY_ID={{{{%STUDY_ID%}}}}"
        "&SESSION_ID={{%SESSION_ID%}}"
    )
    r = join(client, study, None)
    assert r.status_code == 403 and "from Prolific" in r.json()["detail"]
    mturk = {"platform": "mturk", "participant_id": "A1B2C3", "session_id": "3ASSIGN"}
    r = join(client, study, mturk)
    assert r.status_code == 422 and "not this study's platform" in r.json()["detail"]
    preview = {**mturk, "session_id": "ASSIGNMENT_ID_NOT_AVAILABLE"}
    r = join(client, crowd_study(client, researcher, platform="mturk"), preview)
    assert r.status_code == 422 and "preview" in r.text
    for bad in ({"participant_id": "a b"}, {"participant_id": ""}, {"extra": 1}):
        assert join(client, study, {**prolific(), **bad}).status_code == 422, bad
    with factory() as db:
        assert db.scalar(select(func.count()).select_from(StudySession)) == 0
        assert db.scalar(select(func.count()).select_from(Job)) == 0


def test_a_rejoin_with_the_same_submission_resumes_with_a_fresh_token(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = crowd_study(client, researcher)
    key = secrets.token_hex(16)
    first = client.post(
        f"/api/v1/studies/{study}/join", json={"recruitment": prolific(), "join_key": key}
    )
    assert first.status_code == 201 and first.json()["resumed"] is False
    again = join(client, study, prolific())
    assert again.status_code == 200, again.text
    assert again.json()["resumed"] is True
    assert again.json()["session_id"] == first.json()["session_id"]
    assert again.json()["token"] != first.json()["token"]
    # The earlier token is void, and so is the join key that could fetch it.
    assert client.get("/api/v1/session", headers=me(first)).status_code == 401
    assert client.get("/api/v1/session", headers=me(again)).status_code == 200
    with factory() as db:
        s = db.get(StudySession, first.json()["session_id"])
        assert s is not None and s.join_key_hash is None and s.join_token_sealed is None
        assert db.scalar(select(func.count()).select_from(Participant)) == 1
        assert db.scalar(select(func.count()).select_from(StudySession)) == 1
    # The same platform id from another submission: refused, not a second session.
    r = join(client, study, prolific(submission="sub-2"))
    assert r.status_code == 409 and "another submission" in r.json()["detail"]
    assert join(client, study, prolific(pid="someone-else")).status_code == 201


def test_the_end_is_the_platforms_url_and_a_second_start_is_refused(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
) -> None:
    study = crowd_study(client, researcher)
    joined = join(client, study, prolific())
    workers.drain()
    nxt = client.get("/api/v1/session/next", headers=me(joined)).json()
    assert nxt["progress"]["completion_url"] is None
    assert post_answer(client, me(joined), nxt["query"]["id"], feedback=1).status_code == 201
    end = client.get("/api/v1/session", headers=me(joined)).json()
    assert end["status"] == "complete" and end["completion_code"] == "C0MPLETE"
    assert end["completion_url"] == COMPLETE_URL
    r = join(client, study, prolific())
    assert r.status_code == 403 and "already completed" in r.json()["detail"]


def test_declining_consent_ends_on_the_screen_out_code(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = crowd_study(client, researcher, limits={"max_sessions": 1})
    body = {"recruitment": prolific(pid="decliner")}
    r = client.post(f"/api/v1/studies/{study}/decline", json=body)
    assert r.status_code == 200, r.text
    want = {
        "status": "screened_out",
        "completion_code": "SCREENED",
        "completion_url": COMPLETE_URL.replace("C0MPLETE", "SCREENED"),
        "questionnaire_pending": False,
    }
    assert r.json() == want
    assert client.post(f"/api/v1/studies/{study}/decline", json=body).json() == want
    r = join(client, study, prolific(pid="decliner"))
    assert r.status_code == 403 and "declined consent" in r.json()["detail"]
    with factory() as db:
        assert db.scalar(select(func.count()).select_from(Job)) == 0  # nothing renders
        p = db.scalars(select(Participant)).one()
        assert p.declined_at is not None
    # A decline takes no place: the study's one session is still free.
    assert join(client, study, prolific(pid="taker")).status_code == 201
    r = client.post(f"/api/v1/studies/{study}/decline", json={})
    assert r.status_code == 403 and "from Prolific" in r.json()["detail"]


def test_an_open_study_declines_without_a_code(
    client: TestClient, researcher: dict[str, str]
) -> None:
    r = client.post("/api/v1/studies", json=feedback_study(), headers=researcher)
    out = client.post(f"/api/v1/studies/{r.json()['id']}/decline", json={})
    assert out.status_code == 200
    assert (out.json()["completion_code"], out.json()["completion_url"]) == (None, None)
    assert client.post("/api/v1/studies/nope/decline", json={}).status_code == 404


def _ending(cfg: StudyConfig, status: SessionStatus) -> tuple[str | None, str | None]:
    s = StudySession(status=status, completion_code="RANDOM01")
    out = crowd.ending(s, cfg)
    return out.completion_code, out.completion_url


def test_one_mapping_from_status_to_code_and_url() -> None:
    codes: dict[str, Any] = {"completion_code": "DONE-1", "screen_out_code": "OUT_2"}
    prolific_cfg = StudyConfig(
        task="wipe", crowd=CrowdConfig.model_validate({"platform": "prolific", **codes})
    )
    assert _ending(prolific_cfg, SessionStatus.ACTIVE) == (None, None)
    assert _ending(prolific_cfg, SessionStatus.COMPLETE) == (
        "DONE-1",
        "https://app.prolific.com/submissions/complete?cc=DONE-1",
    )
    assert _ending(prolific_cfg, SessionStatus.SCREENED_OUT) == (
        "OUT_2",
        "https://app.prolific.com/submissions/complete?cc=OUT_2",
    )
    own = CrowdConfig.model_validate(
        {"platform": "prolific", "completion_url": "https://lab.example/end/{code}", **codes}
    )
    assert _ending(StudyConfig(task="wipe", crowd=own), SessionStatus.COMPLETE)[1] == (
        "https://lab.example/end/DONE-1"
    )
    open_cfg = StudyConfig(task="wipe")
    assert _ending(open_cfg, SessionStatus.COMPLETE) == ("RANDOM01", None)
    assert _ending(open_cfg, SessionStatus.SCREENED_OUT) == (None, None)


def test_mturk_ends_on_external_submit_with_the_assignment(
    client: TestClient, researcher: dict[str, str], factory: sessionmaker[Session]
) -> None:
    study = crowd_study(client, researcher, platform="mturk")
    rec = {
        "platform": "mturk",
        "participant_id": "A2WORKER",
        "session_id": "3AS&x",
        "study_id": "H",
    }
    assert join(client, study, rec).status_code == 422  # '&' is not an id character
    rec["session_id"] = "3ASSIGN:7"
    joined = join(client, study, rec)
    assert joined.status_code == 201
    with factory() as db:
        s = db.get(StudySession, joined.json()["session_id"])
        assert s is not None
        s.status = SessionStatus.SCREENED_OUT  # as the quality rules would set it
        db.commit()
    end = client.get("/api/v1/session", headers=me(joined)).json()
    assert end["completion_url"] == (
        "https://www.mturk.com/mturk/externalSubmit?assignmentId=3ASSIGN%3A7"
        "&completion_code=SCREENED"
    )


def test_crowd_settings_are_checked_on_create(
    client: TestClient, researcher: dict[str, str]
) -> None:
    cases = [
        ({"completion_code": "SAME", "screen_out_code": "SAME"}, "must differ"),
        ({"completion_url": "javascript:alert(1)//{code}"}, "http(s) URL"),
        ({"completion_url": "https://x.example/done"}, "must contain {code}"),
        ({"completion_url": "https://x.example/{code}/{pid}"}, "must contain {code}"),
        ({"completion_code": "has space"}, "pattern"),
    ]
    for crowd_over, reason in cases:
        body = feedback_study(
            crowd={
                "platform": "prolific",
                "completion_code": "A",
                "screen_out_code": "B",
                **crowd_over,
            }
        )
        r = client.post("/api/v1/studies", json=body, headers=researcher)
        assert r.status_code == 422 and reason in r.text, (crowd_over, r.text)
