"""Hostile input: what one database stores and the other refuses is a 4xx with a reason,
alike on SQLite and PostgreSQL, never a 5xx; after each, the study, the session's next
query and the study's export (JSON Lines and CSV, read to the end) still work."""

from __future__ import annotations

import csv
import importlib
import io
import json
import pkgutil
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta, timezone
from typing import Any

import pytest
from fastapi import APIRouter
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from httpx import Response
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

import server.routes
from server.models import Answer
from server.schemas import no_control_characters
from server.services.exports.csv_text import csv_cell
from tests.support.server import Workers, feedback_study, post_answer, preference_study

NUL = "\u0000"


@dataclass
class World:
    """A feedback study with one participant whose first query is ready."""

    client: TestClient
    researcher: dict[str, str]
    workers: Workers
    study: str = ""
    me: dict[str, str] = field(default_factory=dict)
    session: str = ""
    query: dict[str, Any] = field(default_factory=dict)
    answered: int = 0
    others: int = 0
    """Answers of other sessions in the study (they are in its export too)."""

    def start(self) -> World:
        r = self.client.post("/api/v1/studies", json=feedback_study(), headers=self.researcher)
        assert r.status_code == 201, r.text
        self.study = r.json()["id"]
        self.me, self.session = join(self.client, self.study)
        self.query = self.next()
        return self

    def next(self) -> dict[str, Any]:
        self.workers.drain()
        r = self.client.get("/api/v1/session/next", headers=self.me)
        assert r.status_code == 200 and r.json()["status"] == "ready", r.text
        q: dict[str, Any] = r.json()["query"]
        return q

    def answer(self, **fields: Any) -> Response:
        body = {"answer_id": uuid.uuid4().hex, "query_id": self.query["id"], "feedback": 1}
        return self.client.post("/api/v1/session/answers", json={**body, **fields}, headers=self.me)

    def export(self, fmt: str) -> list[dict[str, Any]]:
        url = f"/api/v1/studies/{self.study}/export?format={fmt}"
        with self.client.stream("GET", url, headers=self.researcher) as r:
            assert r.status_code == 200
            text = r.read().decode()  # to the end: a row that fails cuts the body short
        if fmt == "csv":
            return list(csv.DictReader(io.StringIO(text)))
        return [json.loads(line) for line in text.splitlines()]

    def healthy(self) -> None:
        """The study reads, the next query is the open one, both exports hold every answer."""
        r = self.client.get(f"/api/v1/studies/{self.study}", headers=self.researcher)
        assert r.status_code == 200, r.text
        assert self.client.get(f"/api/v1/sessions/{self.session}", headers=self.researcher).json()[
            "answered"
        ] == (self.answered)
        r = self.client.get("/api/v1/session/next", headers=self.me)
        assert r.status_code == 200 and r.json()["query"]["id"] == self.query["id"], r.text
        for fmt in ("jsonl", "csv"):
            rows = self.export(fmt)
            assert len(rows) == self.answered + self.others, (fmt, rows)


def join(client: TestClient, study: str) -> tuple[dict[str, str], str]:
    r = client.post(f"/api/v1/studies/{study}/join", json={})
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}, r.json()["session_id"]


@pytest.fixture
def world(client: TestClient, researcher: dict[str, str], workers: Workers) -> World:
    return World(client, researcher, workers).start()


def _refused(r: Response, code: int = 422) -> list[dict[str, Any]] | str:
    assert r.status_code == code, (r.status_code, r.text)
    detail: list[dict[str, Any]] | str = r.json()["detail"]
    assert detail
    return detail


def _field_named(r: Response, loc: list[str | int], *words: str) -> None:
    detail = _refused(r)
    assert isinstance(detail, list), detail
    hit = [e for e in detail if e["loc"] == loc]
    assert hit, (loc, detail)
    for word in words:
        assert word in hit[0]["msg"], (word, hit[0])


# -- control characters -------------------------------------------------------------------


def test_control_characters_in_path_parameters(world: World) -> None:
    c, me, res = world.client, world.me, world.researcher
    sid = world.session
    cases: list[tuple[str, str, dict[str, str], str]] = [
        ("POST", "/api/v1/studies/%00/join", {}, "study_id"),  # anonymous
        ("POST", "/api/v1/studies/a%00b/join", {}, "study_id"),
        ("GET", "/api/v1/studies/a%00b", res, "study_id"),
        ("GET", "/api/v1/studies/a%00b/sessions", res, "study_id"),
        ("GET", "/api/v1/studies/a%00b/export", res, "study_id"),
        ("GET", "/api/v1/studies/a%00b/export?format=csv", res, "study_id"),
        ("GET", "/api/v1/sessions/a%00b", res, "session_id"),
        ("GET", f"/api/v1/sessions/{sid}/queries/a%00b/truth", res, "query_id"),
        ("GET", "/api/v1/sessions/a%1Fb/plots/si.png", res, "session_id"),
        ("GET", "/api/v1/clips/a%00b.mp4", {}, "name"),
        ("GET", "/api/v1/studies/a%7Fb", res, "study_id"),  # DEL
        ("GET", "/api/v1/studies/a%C2%85b", res, "study_id"),  # C1 (NEL)
        ("GET", "/api/v1/studies/a%0Ab", res, "study_id"),  # newline: none in an id
    ]
    for method, url, headers, name in cases:
        r = c.request(method, url, headers=headers, json={} if method == "POST" else None)
        _field_named(r, ["path", name], name, "control characters")
        world.healthy()
        if headers:  # without its token, a request is refused for that first
            assert c.request(method, url).status_code == 401
    assert c.get("/api/v1/session", headers=me).status_code == 200


def test_every_path_parameter_is_checked() -> None:
    """Each text path parameter of every router in server.routes is a PathText (a Literal
    such as the plot kind takes only its own values). The pages' /join/{study_id} only
    serves the participant page, which reads the id through the API."""
    checked = 0
    for info in pkgutil.iter_modules(server.routes.__path__):
        router = getattr(importlib.import_module(f"server.routes.{info.name}"), "router", None)
        if not isinstance(router, APIRouter) or info.name == "pages":
            continue
        for route in router.routes:
            assert isinstance(route, APIRoute)
            for param in route.dependant.path_params:
                if param.field_info.annotation is not str:
                    continue
                funcs = [getattr(m, "func", None) for m in param.field_info.metadata]
                assert no_control_characters in funcs, (route.path, param.name)
                checked += 1
    assert checked >= 8


def test_control_characters_in_bodies(world: World) -> None:
    c, res = world.client, world.researcher
    join_url = f"/api/v1/studies/{world.study}/join"
    for bad in (f"a{NUL}b", NUL, "\x07", "a\x7fb", "a\x85b", "tab\there"):
        r = c.post(join_url, json={"external_id": bad})
        _field_named(r, ["body", "external_id"], "external_id", "control characters")
        world.healthy()
    # A lone surrogate cannot be stored as UTF-8 by either database.
    r = c.post(
        join_url,
        content=b'{"external_id": "a\\ud800b"}',
        headers={"Content-Type": "application/json"},
    )
    _field_named(r, ["body", "external_id"], "external_id must be valid Unicode")
    for bad in (f"st{NUL}udy", NUL, "line\nbreak", "\x1b[31mred"):
        r = c.post("/api/v1/studies", json=feedback_study(name=bad), headers=res)
        _field_named(r, ["body", "name"], "name", "control characters")
        world.healthy()
    for blank in ("", " ", " \u3000 "):
        r = c.post("/api/v1/studies", json=feedback_study(name=blank), headers=res)
        _field_named(r, ["body", "name"])
    r = c.post("/api/v1/studies", json=feedback_study(name="  padded  "), headers=res)
    assert r.status_code == 201 and r.json()["name"] == "padded"
    assert c.get("/api/v1/studies", headers=res).json()["count"] == 2  # nothing else stored

    qid = world.query["id"]
    bodies: list[tuple[dict[str, Any], str]] = [
        ({"query_id": f"{qid[:8]}{NUL}{qid[9:]}"}, "query_id"),
        ({"query_id": NUL}, "query_id"),
        ({"answer_id": f"abcdefgh{NUL}"}, "answer_id"),
        ({"answer_id": "abcdefgh\n"}, "answer_id"),
        (
            {"feedback": None, "preference": {"kind": "choice", "clip_id": f"c{NUL}"}},
            "preference",
        ),
    ]
    for fields, name in bodies:
        r = world.answer(**fields)
        detail = _refused(r)
        assert isinstance(detail, list) and name in detail[0]["loc"], detail
        world.healthy()
    r = c.post(join_url, json={"external_id": "worker-17"})
    assert r.status_code == 201


# -- non-finite numbers -------------------------------------------------------------------


def _raw_study(**literals: str) -> bytes:
    """A study body with some fields written as raw JSON literals (NaN, Infinity, 1e400)."""
    body = json.dumps(feedback_study())[:-1]
    return (body + "".join(f', "{k}": {v}' for k, v in literals.items()) + "}").encode()


def test_non_finite_numbers_are_refused_naming_the_field(world: World) -> None:
    c, res = world.client, world.researcher
    json_headers = {**res, "Content-Type": "application/json"}
    cases = [
        ({"si_max_grad_norm": "Infinity"}, "si_max_grad_norm"),
        ({"si_lr": "NaN"}, "si_lr"),
        ({"coach_alpha": "-Infinity"}, "coach_alpha"),
        ({"p": "1e400"}, "p"),  # overflows to infinity when read
        ({"candidates": "[0.8, NaN]"}, "candidates[1]"),
        ({"true_phi": '{"kind": "fixed", "value": Infinity}'}, "true_phi.value"),
    ]
    for literals, name in cases:
        r = c.post("/api/v1/studies", content=_raw_study(**literals), headers=json_headers)
        detail = _refused(r)
        assert isinstance(detail, list)
        msgs = [e["msg"] for e in detail]
        assert f"{name} must be a finite number" in msgs, msgs
        assert not any("less than" in m or "greater than" in m for m in msgs), msgs
        world.healthy()
    assert c.get("/api/v1/studies", headers=res).json()["count"] == 1

    body = {"answer_id": uuid.uuid4().hex, "query_id": world.query["id"], "feedback": 1}
    raw = json.dumps(body)[:-1] + ', "playback_position_s": NaN}'
    r = c.post(
        "/api/v1/session/answers",
        content=raw.encode(),
        headers={**world.me, "Content-Type": "application/json"},
    )
    _field_named(r, ["body", "playback_position_s"], "playback_position_s must be a finite")
    world.healthy()
    for v in ("nan", "inf"):
        r = c.get(f"/api/v1/session/next?wait_s={v}", headers=world.me)
        _field_named(r, ["query", "wait_s"], "wait_s must be a finite number")
    world.healthy()


# -- client times -------------------------------------------------------------------------


def test_client_times_outside_the_query_window_are_refused(world: World) -> None:
    now = datetime.now(UTC)
    cases: list[tuple[dict[str, Any], str]] = [
        ({"shown_at": "0001-01-01T00:00:00+14:00"}, "shown_at"),  # 1 BC in UTC
        ({"answered_at": "9999-12-31T23:59:59-14:00"}, "answered_at"),  # year 10000
        ({"shown_at": "0001-01-01T00:00:00Z"}, "shown_at"),
        ({"shown_at": (now + timedelta(days=1)).isoformat()}, "shown_at"),
        ({"answered_at": (now - timedelta(days=1)).isoformat()}, "answered_at"),
        (
            {"shown_at": now.isoformat(), "answered_at": (now - timedelta(seconds=5)).isoformat()},
            "answered_at",
        ),
    ]
    for fields, name in cases:
        r = world.answer(**fields)
        detail = _refused(r)
        assert name in json.dumps(detail), detail
        world.healthy()

    # Offsets are applied: the export holds the same instants, in UTC, on both databases.
    shown = (now - timedelta(seconds=30)).astimezone(timezone(timedelta(hours=2)))
    answered = datetime.now(UTC).astimezone(timezone(timedelta(hours=-5)))
    r = world.answer(shown_at=shown.isoformat(), answered_at=answered.isoformat())
    assert r.status_code == 201, r.text
    world.answered += 1
    world.query = world.next()  # the COACH update ran and planned the next query
    world.healthy()
    for fmt in ("jsonl", "csv"):
        (row,) = world.export(fmt)
        for key, sent in (("shown_at", shown), ("answered_at", answered)):
            got = datetime.fromisoformat(row[key])
            assert got == sent and got.utcoffset() == timedelta(0), (fmt, key, row[key])


# -- answer ids ---------------------------------------------------------------------------


def test_answer_ids_are_scoped_to_their_session(
    world: World, factory: sessionmaker[Session]
) -> None:
    c = world.client
    other, other_sid = join(c, world.study)
    world.workers.drain()
    theirs = c.get("/api/v1/session/next", headers=other).json()["query"]
    aid = f"shared-{uuid.uuid4().hex[:12]}"
    mine = {"answer_id": aid, "query_id": world.query["id"], "feedback": 1}
    r = c.post("/api/v1/session/answers", json=mine, headers=world.me)
    assert r.status_code == 201, r.text
    world.answered += 1
    # The other session's use of the id is no conflict, and says nothing of the first.
    body = {"answer_id": aid, "query_id": theirs["id"], "feedback": -1}
    r = c.post("/api/v1/session/answers", json=body, headers=other)
    assert r.status_code == 201 and r.json()["answer_id"] == aid, r.text
    assert r.json()["session_id"] == other_sid
    world.others += 1
    # Exactly-once is unchanged within each session: a retry replays, other content is 409.
    for headers, sent in ((world.me, mine), (other, body)):
        again = c.post("/api/v1/session/answers", json=sent, headers=headers)
        assert again.status_code == 200 and again.json()["replayed"] is True
        assert again.json()["answer_id"] == aid
    changed = c.post("/api/v1/session/answers", json={**mine, "feedback": 0}, headers=world.me)
    assert changed.status_code == 409
    world.query = world.next()
    reused = c.post(
        "/api/v1/session/answers",
        json={**mine, "query_id": world.query["id"]},
        headers=world.me,
    )
    assert reused.status_code == 409 and "already used" in reused.json()["detail"]
    world.healthy()
    with factory() as db:
        rows = db.scalars(select(Answer).where(Answer.client_id == aid)).all()
        assert len(rows) == 2 and len({a.id for a in rows}) == 2
        assert all(a.applied_at is not None for a in rows)  # both updates applied
    rows_out = [r for r in world.export("jsonl") if r["answer_id"] == aid]
    assert {r["session_id"] for r in rows_out} == {world.session, other_sid}
    assert all(r["model_version_after"] == 1 for r in rows_out)


# -- CSV ----------------------------------------------------------------------------------


def test_csv_cells_that_would_run_as_formulas_are_quoted() -> None:
    for text in ("=1+1", "+1", "-1", "@SUM(A1)", "\tx", "\rx", "-A1-cmd"):
        assert csv_cell(text) == "'" + text
    for value in ("safe", "", None, -1, -0.5, 3):
        assert csv_cell(value) == value
    assert csv_cell([{"a": "=x"}]) == '[{"a": "=x"}]'


def test_csv_export_neutralises_a_formula_answer_id(world: World) -> None:
    aid = "-A1-formula"
    r = world.answer(answer_id=aid)
    assert r.status_code == 201, r.text
    world.answered += 1
    world.query = world.next()
    world.healthy()
    (row,) = world.export("csv")
    assert row["answer_id"] == "'" + aid and row["feedback"] == "1"
    (line,) = world.export("jsonl")
    assert line["answer_id"] == aid  # JSON is data, not a spreadsheet


# -- long path parameters -----------------------------------------------------------------


def test_long_path_parameters_are_cut_in_errors(world: World) -> None:
    c, res = world.client, world.researcher
    long = "a" * 10_000
    cases = [
        ("GET", f"/api/v1/clips/{long}.mp4", {}),
        ("GET", f"/api/v1/studies/{long}", res),
        ("GET", f"/api/v1/studies/{long}/export", res),
        ("GET", f"/api/v1/sessions/{long}", res),
        ("GET", f"/api/v1/sessions/{world.session}/queries/{long}/truth", res),
        ("POST", f"/api/v1/studies/{long}/join", {}),
    ]
    for method, url, headers in cases:
        r = c.request(method, url, headers=headers, json={} if method == "POST" else None)
        detail = _refused(r, 404)
        assert isinstance(detail, str) and len(detail) < 120 and "…" in detail, detail
        world.healthy()


def test_preference_answers_with_hostile_clip_ids(
    client: TestClient, researcher: dict[str, str], workers: Workers
) -> None:
    study = client.post("/api/v1/studies", json=preference_study(), headers=researcher).json()
    me, _ = join(client, study["id"])
    workers.drain()
    q = client.get("/api/v1/session/next", headers=me).json()["query"]
    for clip_id in (f"{q['clips'][0]['id']}{NUL}", "x" * 65):
        r = post_answer(client, me, q["id"], preference={"kind": "choice", "clip_id": clip_id})
        detail = _refused(r)
        assert isinstance(detail, list) and detail[0]["loc"][:3] == [
            "body",
            "preference",
            "clip_id",
        ]
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200 and r.json()["query"]["id"] == q["id"]
