"""Access control: EVERY route in the OpenAPI schema × {anonymous, participant A,
participant B, researcher, other researcher}, plus CORS, body limits, headers, clip paths."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.app import create_app
from server.db import transaction
from server.models import Researcher
from server.routes.pages import import_map_hashes
from server.security import clip_path, hash_token, is_salted, verify_secret
from server.services.researchers import add_researcher
from server.settings import Settings
from tests.support.server import Workers, preference_study

IDENTITIES = ("anonymous", "participant_a", "participant_b", "researcher", "other_researcher")


@dataclass
class World:
    """Researcher R owns study S with participants A and B (each with a ready query);
    researcher O owns study T with participant C. Routes are exercised on A's side."""

    headers: dict[str, dict[str, str]]
    study: str
    other_study: str
    session_a: str
    session_b: str
    session_c: str
    query_a: str
    query_b: str
    clip_a: str
    """An MP4 clip's file name (a video study's): the public, content-addressed route."""
    clip_a_id: str
    """A's first state clip (the study draws clips in the browser)."""
    scene_a: str
    """The file name of the manifest A's state clips are drawn in."""


def _bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _join(client: TestClient, study: str) -> tuple[str, dict[str, str]]:
    r = client.post(f"/api/v1/studies/{study}/join", json={})
    assert r.status_code == 201, r.text
    return r.json()["session_id"], _bearer(r.json()["token"])


def _ready(client: TestClient, me: dict[str, str]) -> dict[str, Any]:
    r = client.get("/api/v1/session/next", headers=me)
    assert r.status_code == 200, r.text
    q: dict[str, Any] = r.json()["query"]
    return q


@pytest.fixture
def world(
    client: TestClient,
    researcher: dict[str, str],
    workers: Workers,
    factory: sessionmaker[Session],
) -> World:
    with transaction(factory) as db:
        _, other_token = add_researcher(db, "other")
    other = _bearer(other_token)
    study = client.post("/api/v1/studies", json=preference_study(), headers=researcher).json()
    other_study = client.post("/api/v1/studies", json=preference_study(), headers=other).json()
    sa, a = _join(client, study["id"])
    sb, b = _join(client, study["id"])
    sc, _c = _join(client, other_study["id"])
    video = preference_study(name="video", clips="video")
    _, d = _join(
        client, client.post("/api/v1/studies", json=video, headers=researcher).json()["id"]
    )
    workers.drain()
    qa, qb = _ready(client, a), _ready(client, b)
    mp4 = _ready(client, d)["clips"][0]
    return World(
        headers={
            "anonymous": {},
            "participant_a": a,
            "participant_b": b,
            "researcher": researcher,
            "other_researcher": other,
        },
        study=study["id"],
        other_study=other_study["id"],
        session_a=sa,
        session_b=sb,
        session_c=sc,
        query_a=qa["id"],
        query_b=qb["id"],
        clip_a=mp4["url"].rsplit("/", 1)[1],
        clip_a_id=qa["clips"][0]["id"],
        scene_a=qa["clips"][0]["manifest_url"].rsplit("/", 1)[1],
    )


Check = Callable[[httpx.Response, World], bool]
R401 = 401
ANY_OK: Check = lambda r, w: True  # noqa: E731


@dataclass
class Expect:
    """A request for one route, and the status each identity must get (plus a body check)."""

    path: str
    status: dict[str, int]
    json: Callable[[World], dict[str, Any]] | None = None
    check: dict[str, Check] | None = None


def _researcher_only(ok: int = 200) -> dict[str, int]:
    return {
        "anonymous": R401,
        "participant_a": R401,
        "participant_b": R401,
        "researcher": ok,
        "other_researcher": 404,  # not yours: indistinguishable from absent
    }


def _participant_only(a: int, b: int) -> dict[str, int]:
    return {
        "anonymous": R401,
        "participant_a": a,
        "participant_b": b,
        "researcher": R401,
        "other_researcher": R401,
    }


def _everyone(code: int) -> dict[str, int]:
    return dict.fromkeys(IDENTITIES, code)


def _own_session(r: httpx.Response, w: World, sid_key: str, want: str) -> bool:
    body = r.json()
    for k in sid_key.split("."):
        body = body[k]
    return bool(body == want)


MATRIX: dict[tuple[str, str], Expect] = {
    ("get", "/api/v1/health"): Expect("/api/v1/health", _everyone(200)),
    ("post", "/api/v1/studies"): Expect(
        "/api/v1/studies",
        {**_researcher_only(201), "other_researcher": 201},
        json=lambda w: preference_study(name="matrix"),
    ),
    ("get", "/api/v1/studies"): Expect(
        "/api/v1/studies",
        {**_researcher_only(), "other_researcher": 200},
        check={
            "researcher": lambda r, w: w.study in {s["id"] for s in r.json()["data"]},
            "other_researcher": lambda r, w: w.study not in {s["id"] for s in r.json()["data"]},
        },
    ),
    ("get", "/api/v1/studies/{study_id}"): Expect("/api/v1/studies/{study}", _researcher_only()),
    ("get", "/api/v1/studies/{study_id}/pool"): Expect(
        "/api/v1/studies/{study}/pool", _researcher_only()
    ),
    ("get", "/api/v1/studies/{study_id}/quality"): Expect(
        "/api/v1/studies/{study}/quality", _researcher_only()
    ),
    ("post", "/api/v1/studies/{study_id}/join"): Expect(  # join links are public by design
        "/api/v1/studies/{study}/join", _everyone(201), json=lambda w: {}
    ),
    # Declining is as public as joining (an open study: a goodbye and no code).
    ("post", "/api/v1/studies/{study_id}/decline"): Expect(
        "/api/v1/studies/{study}/decline", _everyone(200), json=lambda w: {}
    ),
    ("get", "/api/v1/session/questionnaire"): Expect(
        "/api/v1/session/questionnaire", _participant_only(200, 200)
    ),
    ("post", "/api/v1/session/questionnaire"): Expect(  # the study has none
        "/api/v1/session/questionnaire", _participant_only(404, 404), json=lambda w: {"answers": {}}
    ),
    ("get", "/api/v1/session"): Expect(
        "/api/v1/session",
        _participant_only(200, 200),
        check={
            "participant_a": lambda r, w: _own_session(r, w, "session_id", w.session_a),
            "participant_b": lambda r, w: _own_session(r, w, "session_id", w.session_b),
        },
    ),
    ("get", "/api/v1/session/next"): Expect(
        "/api/v1/session/next",
        _participant_only(200, 200),
        check={
            "participant_a": lambda r, w: _own_session(r, w, "query.id", w.query_a),
            "participant_b": lambda r, w: _own_session(r, w, "query.id", w.query_b),
        },
    ),
    ("get", "/api/v1/studies/{study_id}/sessions"): Expect(
        "/api/v1/studies/{study}/sessions",
        _researcher_only(),
        check={"researcher": lambda r, w: r.json()["count"] >= 2},
    ),
    ("get", "/api/v1/sessions/{session_id}"): Expect(
        "/api/v1/sessions/{session_a}", _researcher_only()
    ),
    ("get", "/api/v1/sessions/{session_id}/queries/{query_id}/truth"): Expect(
        "/api/v1/sessions/{session_a}/queries/{query_a}/truth", _researcher_only()
    ),
    ("get", "/api/v1/sessions/{session_id}/timeline"): Expect(
        "/api/v1/sessions/{session_a}/timeline", _researcher_only()
    ),
    ("get", "/api/v1/sessions/{session_id}/plots/{kind}.png"): Expect(
        "/api/v1/sessions/{session_a}/plots/si.png", _researcher_only()
    ),
    ("get", "/api/v1/studies/{study_id}/export"): Expect(
        "/api/v1/studies/{study}/export", _researcher_only()
    ),
    # Clips are capability URLs: the SHA-256 of the MP4 itself (256 bits nobody can guess
    # without holding the video). Anyone holding the URL may fetch it; see SECURITY.md.
    ("get", "/api/v1/clips/{name}"): Expect("/api/v1/clips/{clip_a}", _everyone(200)),
    ("get", "/api/v1/scenes/{name}"): Expect("/api/v1/scenes/{scene_a}", _everyone(200)),
    # A session's clips: only its own participant (B's 404 says nothing of A's clip)...
    ("get", "/api/v1/session/clips/{name}"): Expect(
        "/api/v1/session/clips/{clip_a_id}.state", _participant_only(200, 404)
    ),
    # ... and the researcher who owns the study (the session replay).
    ("get", "/api/v1/sessions/{session_id}/clips/{name}"): Expect(
        "/api/v1/sessions/{session_a}/clips/{clip_a_id}.state", _researcher_only()
    ),
    # Last: A's answer to A's query (B must be refused with 403 before A answers).
    ("post", "/api/v1/session/answers"): Expect(
        "/api/v1/session/answers",
        _participant_only(201, 403),
        json=lambda w: {
            "answer_id": uuid.uuid4().hex,
            "query_id": w.query_a,
            "preference": {"kind": "choice", "clip_id": w.clip_a_id},
        },
    ),
}
ORDER = ("anonymous", "participant_b", "researcher", "other_researcher", "participant_a")


def test_matrix_covers_every_route_in_the_schema(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    routes = {(m, p) for p, ops in spec["paths"].items() for m in ops}
    assert routes == set(MATRIX), "add every new route to MATRIX with its expected statuses"


def _matrix(client: TestClient, world: World) -> None:
    fmt = {k: v for k, v in world.__dict__.items() if isinstance(v, str)}
    failures = []
    for (method, _), exp in MATRIX.items():
        url = exp.path.format(**fmt)
        for who in ORDER:
            body = exp.json(world) if exp.json else None
            r = client.request(method.upper(), url, json=body, headers=world.headers[who])
            ok = r.status_code == exp.status[who]
            if ok and exp.check and who in exp.check:
                ok = exp.check[who](r, world)
            if not ok:
                failures.append(f"{method.upper()} {url} as {who}: {r.status_code} {r.text[:120]}")
    assert not failures, "\n".join(failures)


def _cross_tenant_ids_are_refused(client: TestClient, world: World) -> None:
    h = world.headers
    # The other researcher, through its own session, cannot reach R's query.
    url = f"/api/v1/sessions/{world.session_c}/queries/{world.query_a}/truth"
    assert client.get(url, headers=h["other_researcher"]).status_code == 404
    # R cannot read O's study, its sessions or its export.
    for path in ("", "/sessions", "/export"):
        url = f"/api/v1/studies/{world.other_study}{path}"
        assert client.get(url, headers=h["researcher"]).status_code == 404
    # B cannot answer A's query, even with A's clip id; nothing is written.
    body = {
        "answer_id": uuid.uuid4().hex,
        "query_id": world.query_a,
        "preference": {"kind": "tie"},
    }
    assert (
        client.post("/api/v1/session/answers", json=body, headers=h["participant_b"]).status_code
        == 403
    )
    # Tokens are not interchangeable, and malformed ones are refused the same way.
    for bad in (b"", b"x", b"a" * 5000, b"Bearer", "\u00e9".encode() * 20, b"a b c d e f g h"):
        hdr = {"Authorization": b"Bearer " + bad}
        assert client.get("/api/v1/session", headers=hdr).status_code == 401
        assert client.get("/api/v1/studies", headers=hdr).status_code == 401


def _tokens_are_random_and_hashed_at_rest(
    client: TestClient, world: World, factory: sessionmaker[Session]
) -> None:
    token = world.headers["participant_a"]["Authorization"].split()[1]
    assert len(token) >= 43  # 256 bits, URL-safe base64
    with factory() as db:
        hashes = set(db.scalars(select(Researcher.token_hash)))
        operator = world.headers["researcher"]["Authorization"].split()[1]
        assert hash_token(operator) not in hashes and operator not in hashes  # salted, slow
        assert sum(verify_secret(operator, h) for h in hashes if is_salted(h)) == 1
        from server.models import StudySession

        rows = db.scalars(select(StudySession.token_hash)).all()
        assert hash_token(token) in rows and token not in rows


def _clip_paths_never_escape_the_clip_dir(
    client: TestClient, world: World, settings: Settings
) -> None:
    root = settings.clip_root.resolve()
    outside = root.parent / "secret.mp4"
    outside.write_bytes(b"PRIVATE-BYTES")
    for name in (
        "../secret.mp4",
        "..%2fsecret.mp4",
        "%2e%2e%2fsecret.mp4",
        "..\\secret.mp4",
        "/etc/passwd",
        "a" * 64 + ".mp4/../../secret.mp4",
        "A" * 64 + ".mp4",
        "0" * 63 + ".mp4",
        "0" * 64 + ".mp4.mp4",
        "0" * 64 + ".MP4",
        "0" * 64,
    ):
        r = client.get(f"/api/v1/clips/{name}")
        assert r.status_code == 404, (name, r.status_code)
        assert b"PRIVATE-BYTES" not in r.content
    assert client.get("/api/v1/clips/" + "0" * 64 + ".mp4").status_code == 404  # unknown sha
    for sha in ("0" * 64, world.clip_a.split(".")[0]):
        p = clip_path(settings.clip_root, sha)
        assert p is not None and p.resolve().is_relative_to(root)
    for bad in ("../x", "0" * 63 + "/", "", "g" * 64):
        assert clip_path(settings.clip_root, bad) is None


def test_cors_closed_by_default(client: TestClient) -> None:
    pre = client.options(
        "/api/v1/studies",
        headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"},
    )
    assert "access-control-allow-origin" not in pre.headers
    r = client.get("/api/v1/health", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def test_cors_when_configured_allows_only_those_origins(
    settings: Settings, factory: sessionmaker[Session]
) -> None:
    s = settings.model_copy(update={"cors_origins": ["https://lab.example"]})
    with TestClient(create_app(s, factory)) as c:
        ok = c.options(
            "/api/v1/studies",
            headers={"Origin": "https://lab.example", "Access-Control-Request-Method": "POST"},
        )
        assert ok.headers["access-control-allow-origin"] == "https://lab.example"
        assert "access-control-allow-credentials" not in ok.headers
        bad = c.get("/api/v1/health", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in bad.headers


def test_body_size_limit(
    client: TestClient, researcher: dict[str, str], settings: Settings
) -> None:
    big = b'{"name": "' + b"x" * settings.max_body_bytes + b'"}'
    hdr = {**researcher, "Content-Type": "application/json"}
    r = client.post("/api/v1/studies", content=big, headers=hdr)
    assert r.status_code == 413 and "request body over" in r.json()["detail"]

    def chunks() -> Any:  # no Content-Length: counted while read
        for _ in range(settings.max_body_bytes // 1024 + 2):
            yield b" " * 1024

    r = client.post("/api/v1/session/answers", content=chunks(), headers=hdr)
    assert r.status_code == 413
    r = client.post("/api/v1/studies", content=b"{}", headers={**hdr, "Content-Length": "zz"})
    assert r.status_code == 400
    # A body under the limit still reaches validation.
    assert client.post("/api/v1/studies", json={}, headers=researcher).status_code == 422


@pytest.mark.parametrize("page", ["/", "/join/abc", "/dashboard"])
def test_security_headers_on_pages(client: TestClient, page: str) -> None:
    r = client.get(page)
    assert r.status_code == 200
    csp = r.headers["content-security-policy"]
    directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
    # 'self' and the hashes of the pages' import maps (the one inline script they have).
    sources = directives["script-src"].split()
    assert sources[0] == "'self'" and "unsafe" not in directives["script-src"]
    assert sources[1:] == import_map_hashes() and all(h.startswith("'sha256-") for h in sources[1:])
    assert directives["frame-ancestors"] == "'none'" and directives["object-src"] == "'none'"
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "no-referrer"
    assert r.headers["x-frame-options"] == "DENY"


def test_pages_use_only_external_module_scripts(client: TestClient) -> None:
    """What the CSP allows: every <script> is an ES module from /static, none inline but
    the import map (allowed by its hash; byte-identical on every page; it maps "three" onto
    /static), no inline event handlers; every script it names is served (as JavaScript,
    nosniff)."""
    import json
    import re

    from server.routes.pages import import_map_hashes

    web = Path(__file__).resolve().parents[2] / "web"
    import_maps: set[str] = set()
    csp = client.get("/").headers["content-security-policy"]
    for digest in import_map_hashes():
        assert digest in csp
    three = client.get("/static/vendor/three/three.module.js")
    assert three.status_code == 200 and "javascript" in three.headers["content-type"]
    for html in web.glob("*.html"):
        text = html.read_text()
        scripts = re.findall(r"<script\b([^>]*)>(.*?)</script>", text, flags=re.S | re.I)
        maps = [inner for attrs, inner in scripts if attrs.strip() == 'type="importmap"']
        assert len(maps) <= 1, f"more than one import map in {html.name}"
        import_maps.update(maps)
        for attrs, inner in scripts:
            if attrs.strip() == 'type="importmap"':
                assert set(json.loads(inner)["imports"]) == {"three"}, html.name
                for target in json.loads(inner)["imports"].values():
                    assert target.startswith("/static/"), (html.name, target)
                    assert client.get(target).status_code == 200, target
                continue
            assert inner.strip() == "", f"inline script in {html.name}"
            assert 'type="module"' in attrs, html.name
            src = re.search(r'src="([^"]+)"', attrs)
            assert src and src.group(1).startswith("/static/"), html.name
            r = client.get(src.group(1))
            assert r.status_code == 200 and "javascript" in r.headers["content-type"]
        assert not re.search(r"\son[a-z]+\s*=", text, flags=re.I), f"inline handler: {html.name}"
        assert "javascript:" not in text
    assert len(import_maps) == 1, "the pages' import maps differ (one CSP hash each)"
    for js in (web / "js").rglob("*.js"):  # imports stay on /static (the CSP's 'self')
        for spec in re.findall(r"""(?:import|from)\s*\(?\s*['"]([^'"]+)['"]""", js.read_text()):
            # "three" is the one bare specifier: the import map resolves it to /static.
            assert spec == "three" or spec.startswith(("./", "../", "/static/")), (js.name, spec)
        assert "eval(" not in js.read_text() and "new Function" not in js.read_text()


def test_docs_get_headers_but_no_csp(client: TestClient) -> None:
    r = client.get("/docs")
    assert r.status_code == 200 and r.headers["x-content-type-options"] == "nosniff"
    assert "content-security-policy" not in r.headers


def _researcher_add_cli_makes_a_working_scoped_token(
    client: TestClient,
    settings: Settings,
    factory: sessionmaker[Session],
    world: World,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import json

    from coachlab.cli import main

    monkeypatch.setenv("COACHLAB_ENVIRONMENT", "test")
    monkeypatch.setenv("COACHLAB_DATABASE_URL", settings.database_url)
    monkeypatch.setenv("COACHLAB_RESEARCHER_TOKEN", "unused-by-this-command-0123456789")
    capsys.readouterr()
    assert main(["researcher", "add", "third lab", "--json"]) == 0
    made = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    me = _bearer(made["token"])
    assert client.get("/api/v1/studies", headers=me).json()["count"] == 0
    assert client.get(f"/api/v1/studies/{world.study}", headers=me).status_code == 404
    with factory() as db:  # the token itself is nowhere in the store
        row = db.get(Researcher, made["id"])
        assert row is not None and row.token_hash == hash_token(made["token"])
    assert main(["researcher", "list"]) == 0
    assert "third lab" in capsys.readouterr().out


def test_authorisation(
    client: TestClient,
    world: World,
    settings: Settings,
    factory: sessionmaker[Session],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """One world (it takes renders to build) for the matrix and the checks around it."""
    _matrix(client, world)
    _cross_tenant_ids_are_refused(client, world)
    _tokens_are_random_and_hashed_at_rest(client, world, factory)
    _clip_paths_never_escape_the_clip_dir(client, world, settings)
    _researcher_add_cli_makes_a_working_scoped_token(
        client, settings, factory, world, monkeypatch, capsys
    )
