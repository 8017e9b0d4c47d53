"""Simulated participants that answer through the public HTTP API only.

Each joins a study, polls for the next query, asks the researcher-only truth
endpoint what a person would see (the step outcome, or each clip's visible
outcome; the pixel teacher, `--teacher pixel`, asks nothing of it and instead
downloads the clips by their URLs and reads their frames), lets a `core.humans` teacher
answer, and posts the answer with a
client-generated answer id (retried on connection errors: never lost, never
doubled). Learning curves come from the researcher's session view.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, ClassVar

import httpx
import numpy as np

from core.humans.base import PreferenceAnswer, QueryTruth
from core.humans.feedback import ScriptedFeedbackTeacher
from core.humans.outcomes import ClipOutcome, StepOutcome
from core.humans.pixel import PixelTeacher, is_pixel
from core.humans.registry import (
    PreferenceTeacherSpec,
    make_feedback_teacher,
    make_preference_teacher,
)


@dataclass
class SessionRun:
    session_id: str
    answers: int = 0
    feedback_waits: list[float] = field(default_factory=list)
    """Seconds from sending an answer to the next query being ready (a feedback step next)."""
    preference_waits: list[float] = field(default_factory=list)
    first_wait: float | None = None
    """Seconds from joining to the first query being ready (no answer precedes it)."""
    coverage_by_episode: list[float] = field(default_factory=list)
    verdicts_by_episode: list[int] = field(default_factory=list)
    """Non-zero feedback answers given in each episode (the last one may be unfinished)."""
    max_wall_run: int = 0
    """The longest run of consecutive wall-bump steps this participant was shown."""
    si_error: list[float] = field(default_factory=list)
    si_estimate: list[float] = field(default_factory=list)
    true_phi: float | None = None
    controller: str | None = None
    completion_code: str | None = None
    error: str | None = None
    clip_bytes: list[int] = field(default_factory=list)
    """Bytes of each clip downloaded as the page does (`Behaviour.fetch_clips`)."""


def _request(client: httpx.Client, method: str, url: str, **kw: Any) -> httpx.Response:
    """Retry on connection problems (the same request: answers carry their id)."""
    for attempt in range(60):
        try:
            return client.request(method, url, **kw)
        except (httpx.ConnectError, httpx.ReadError, httpx.RemoteProtocolError, httpx.ReadTimeout):
            time.sleep(min(0.05 * 2**attempt, 1.0))
    raise RuntimeError(f"{method} {url}: server unreachable")


LONG_POLL_S = 5.0
"""How long GET next may be held by the server per request (see docs/server.md)."""


@dataclass(frozen=True)
class Behaviour:
    """How a simulated participant paces itself.

    `watch`: before answering, watch the query's clip through once (sleep for the
    longest clip's duration: preference clips play side by side, looped), then take
    `decide_s` more, as a person would; otherwise answer at once (tests).
    """

    watch: bool = False
    decide_s: float = 0.0
    fetch_clips: bool = False
    """Download each query's clips as the page does (state clips and, once, their scene;
    an MP4 study's videos), so the server pays for serving them (`coachlab bench api`)."""

    def think_s(self, query: dict[str, Any]) -> float:
        if not self.watch:
            return self.decide_s
        return max((c["duration_s"] for c in query["clips"]), default=0.0) + self.decide_s


def run_session(
    url: str,
    study_id: str,
    teacher: str,
    token: str,
    seed: int = 0,
    poll_s: float = 0.02,
    timeout_s: float = 600.0,
    behaviour: Behaviour | None = None,
    wait_s: float = LONG_POLL_S,
) -> SessionRun:
    """One participant: the wait recorded per answer runs from sending the answer to
    the next query being ready (so render-ahead during the think time counts).

    GET next long-polls (`wait_s`: the server answers the moment the query is ready);
    `wait_s=0` polls every `poll_s` instead, as a client of an older server would."""
    behaviour = behaviour or Behaviour()
    rng = np.random.default_rng(seed)
    research = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=url, timeout=30.0) as client:
        r = _request(client, "POST", f"/api/v1/studies/{study_id}/join", json={})
        r.raise_for_status()
        joined = r.json()
        run = SessionRun(joined["session_id"])
        me = {"Authorization": f"Bearer {joined['token']}"}
        fb_teacher = pref_teacher = None
        scenes: set[str] = set()
        judge = PixelTeacher(joined["task"], teacher) if is_pixel(teacher) else None
        wall_run = 0
        deadline = time.monotonic() + timeout_s
        joined_at = time.perf_counter()
        sent_at: float | None = None
        shown_at = time.perf_counter()
        while time.monotonic() < deadline:
            r = _request(
                client,
                "GET",
                "/api/v1/session/next",
                headers=me,
                params={"wait_s": wait_s} if wait_s > 0 else None,
            )
            r.raise_for_status()
            nxt = r.json()
            if nxt["status"] == "complete":
                run.completion_code = nxt["progress"]["completion_code"]
                break
            if nxt["status"] == "rendering":
                if wait_s <= 0:
                    time.sleep(poll_s)
                continue
            q = nxt["query"]
            shown_at = time.perf_counter()
            if sent_at is not None:
                waits = run.feedback_waits if q["kind"] == "feedback" else run.preference_waits
                waits.append(shown_at - sent_at)
            elif run.first_wait is None:
                run.first_wait = shown_at - joined_at
            body: dict[str, Any] = {"answer_id": uuid.uuid4().hex, "query_id": q["id"]}
            step: StepOutcome | None = None
            if judge is not None:  # the pixel teacher: the clips' bytes and this JSON only
                step = pixel_answer(client, q, judge, rng, body, me)
            else:
                truth = _request(
                    client,
                    "GET",
                    f"/api/v1/sessions/{run.session_id}/queries/{q['id']}/truth",
                    headers=research,
                )
                truth.raise_for_status()
                t = truth.json()
                if q["kind"] == "feedback":
                    fb_teacher = fb_teacher or feedback_teacher(teacher)
                    step = StepOutcome(**t["step"])
                    body["feedback"] = int(fb_teacher.feedback(step, rng))
                else:
                    pref_teacher = pref_teacher or preference_teacher(teacher)
                    outcomes = [ClipOutcome.from_dict(c["outcome"]) for c in t["clips"]]
                    truth_q = (
                        None
                        if pref_teacher.needs_clips
                        else QueryTruth(tuple(c["candidate"] for c in t["clips"]), t["true_phi"])
                    )
                    ans = pref_teacher.prefer(outcomes, rng, truth_q)
                    if ans.is_choice:
                        assert ans.choice is not None
                        body["preference"] = {
                            "kind": "choice",
                            "clip_id": t["clips"][ans.choice]["clip_id"],
                        }
                    else:
                        body["preference"] = {"kind": ans.kind}
            if step is not None:
                f = body["feedback"]
                if step.step_index == 0 or not run.verdicts_by_episode:
                    run.verdicts_by_episode.append(0)
                    wall_run = 0
                run.verdicts_by_episode[-1] += f != 0
                wall_run = wall_run + 1 if step.wall_bump else 0
                run.max_wall_run = max(run.max_wall_run, wall_run)
            if behaviour.fetch_clips and judge is None:
                run.clip_bytes += fetch_clips(client, q, me, scenes)
            think = behaviour.think_s(q) - (time.perf_counter() - shown_at)
            if think > 0:
                time.sleep(think)
            sent_at = time.perf_counter()
            r = _request(client, "POST", "/api/v1/session/answers", headers=me, json=body)
            if r.status_code not in (200, 201):
                run.error = f"answer refused: {r.status_code} {r.text}"
                break
            run.answers += 1
        while True:  # the last answer's update may still be in flight
            s = _request(client, "GET", f"/api/v1/sessions/{run.session_id}", headers=research)
            s.raise_for_status()
            info = s.json()
            if info["applied"] >= info["answered"] or time.monotonic() > deadline:
                break
            time.sleep(poll_s)
        run.true_phi = info["true_phi"]
        run.controller = info["controller"]
        run.coverage_by_episode = info["metrics"]["coverage_by_episode"]
        run.si_estimate = [p["estimate"] for p in info["metrics"]["si"]]
        run.si_error = [p["error"] for p in info["metrics"]["si"]]
    return run


def simulate(
    url: str,
    study_id: str,
    teacher: str,
    token: str,
    sessions: int = 1,
    concurrency: int = 1,
    seed: int = 0,
    behaviour: Behaviour | None = None,
) -> list[SessionRun]:
    """Run `sessions` simulated participants, `concurrency` at a time."""
    with ThreadPoolExecutor(max_workers=max(1, concurrency)) as pool:
        futures = [
            pool.submit(run_session, url, study_id, teacher, token, seed + i, behaviour=behaviour)
            for i in range(sessions)
        ]
        return [f.result() for f in futures]


def verdicts_to(run: SessionRun, target: float = 0.9) -> int | None:
    """Non-zero verdicts given by the end of the first finished episode with coverage ≥ target."""
    total = 0
    for cov, n in zip(run.coverage_by_episode, run.verdicts_by_episode, strict=False):
        total += n
        if cov >= target:
            return total
    return None


def format_curves(runs: list[SessionRun]) -> str:
    lines = []
    for r in runs:
        lines.append(
            f"session {r.session_id}: {r.answers} answers, code {r.completion_code}"
            + (f", error {r.error}" if r.error else "")
        )
        if r.coverage_by_episode:
            lines.append(
                "  coverage per episode: " + " ".join(f"{c:.2f}" for c in r.coverage_by_episode)
            )
        if r.verdicts_by_episode:
            lines.append(
                "  non-zero verdicts per episode: "
                + " ".join(str(n) for n in r.verdicts_by_episode)
                + f"; to coverage >= 0.9: {verdicts_to(r)}; longest wall-bump run "
                + str(r.max_wall_run)
            )
        if r.si_error:
            lines.append(
                f"  true phi {r.true_phi}; SI error per preference step: "
                + " ".join(f"{e:.3f}" for e in r.si_error)
            )
    return "\n".join(lines)


# -- a simulated crowd: a mix of teachers, ranked by the server's reliability estimates ----

RANDOM = "random"
"""A teacher that answers without looking (an inattentive participant)."""


@dataclass(frozen=True)
class RandomTeacher:
    """A uniformly drawn clip for every preference, a uniformly drawn verdict per step."""

    needs_clips: ClassVar[bool] = True

    def prefer(
        self,
        outcomes: Sequence[ClipOutcome],
        rng: np.random.Generator,
        truth: QueryTruth | None = None,
    ) -> PreferenceAnswer:
        return PreferenceAnswer.choose(int(rng.integers(len(outcomes))))

    def feedback(self, step: StepOutcome, rng: np.random.Generator) -> int:
        return int(rng.integers(3)) - 1


def preference_teacher(spec: str) -> PreferenceTeacherSpec | RandomTeacher:
    return RandomTeacher() if spec == RANDOM else make_preference_teacher(spec)


def feedback_teacher(spec: str) -> ScriptedFeedbackTeacher | RandomTeacher:
    return RandomTeacher() if spec == RANDOM else make_feedback_teacher(spec)


def parse_crowd(spec: str) -> list[tuple[str, int]]:
    """'perfect:4,wrong:0.3:4,random:4' -> [(teacher spec, count), ...]: each member is a
    teacher spec and a count after its last ':' (a bpref spec's own commas are kept)."""
    out: list[tuple[str, int]] = []
    part = ""
    for token in spec.split(","):
        part = f"{part},{token}" if part else token
        teacher, sep, count = part.strip().rpartition(":")
        if sep and count.isdigit():
            if int(count) < 1:
                raise ValueError(f"crowd {spec!r}: {teacher!r} needs a count of at least 1")
            preference_teacher(teacher)  # refuse an unknown teacher before anyone joins
            out.append((teacher, int(count)))
            part = ""
    if part or not out:
        raise ValueError(
            f"crowd {spec!r}: expected TEACHER:COUNT items separated by commas, e.g. "
            "'perfect:4,wrong:0.3:4,random:4'"
        )
    return out


def true_eps(teacher: str, n_way: int) -> float | None:
    """A teacher's mistake rate as the answer model counts it (None: no single rate)."""
    name, _, body = teacher.partition(":")
    if teacher == RANDOM:
        return (n_way - 1) / n_way
    if name == "perfect" and not body:
        return 0.0
    if name in ("wrong", "mistake", "visible") and body:
        return float(body)
    return None


def simulate_crowd(
    url: str,
    study_id: str,
    crowd: list[tuple[str, int]],
    token: str,
    concurrency: int = 1,
    seed: int = 0,
) -> dict[str, Any]:
    """Run every member of `crowd` through the API, then read the study's quality report
    and rank the sessions by estimated ε (most reliable first) against each teacher's
    true rate."""
    teachers = [t for t, k in crowd for _ in range(k)]
    with ThreadPoolExecutor(max_workers=max(1, concurrency)) as pool:
        futures = [
            pool.submit(run_session, url, study_id, t, token, seed + i)
            for i, t in enumerate(teachers)
        ]
        runs = [f.result() for f in futures]
    research = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=url, timeout=60.0, headers=research) as client:
        study = _request(client, "GET", f"/api/v1/studies/{study_id}")
        study.raise_for_status()
        quality = _request(client, "GET", f"/api/v1/studies/{study_id}/quality")
        quality.raise_for_status()
    n_way = int(study.json()["config"]["n_way"])
    report = quality.json()
    rows = {r["session_id"]: r for r in report["sessions"]}
    members = []
    for teacher, run in zip(teachers, runs, strict=True):
        q = rows[run.session_id]
        truth = true_eps(teacher, n_way)
        members.append(
            {
                "session_id": run.session_id,
                "teacher": teacher,
                "answers": q["answered"],
                "error": run.error,
                "true_eps": truth,
                "eps": q["eps"]["mean"],
                "eps_low": q["eps"]["low"],
                "eps_high": q["eps"]["high"],
                "eps_error": None if truth is None else abs(q["eps"]["mean"] - truth),
                "catch_accuracy": q["catch_accuracy"],
                "repeat_agreement": q["repeat_agreement"],
                "status": q["status"],
            }
        )
    members.sort(key=lambda m: m["eps"])
    for rank, m in enumerate(members, 1):
        m["rank"] = rank
    n_random = sum(m["teacher"] == RANDOM for m in members)
    return {
        "study_id": study_id,
        "crowd": [{"teacher": t, "count": k} for t, k in crowd],
        "alpha": report["alpha"],
        "alpha_units": report["alpha_units"],
        "members": members,
        "random_ranked_last": n_random > 0
        and all(m["teacher"] == RANDOM for m in members[len(members) - n_random :]),
    }


def format_crowd(report: dict[str, Any]) -> str:
    lines = [f"{'rank':>4} {'teacher':<14} {'answers':>7} {'eps [95% interval]':<22} truth"]
    for m in report["members"]:
        truth = "-" if m["true_eps"] is None else f"{m['true_eps']:.2f}"
        lines.append(
            f"{m['rank']:>4} {m['teacher']:<14} {m['answers']:>7} "
            f"{m['eps']:.3f} [{m['eps_low']:.3f}, {m['eps_high']:.3f}]  {truth}"
        )
    alpha = report["alpha"]
    lines.append(
        f"random teachers ranked last: {report['random_ranked_last']}; Krippendorff's alpha "
        + (f"{alpha:.3f}" if alpha is not None else "n/a")
        + f" on {report['alpha_units']} shared queries"
    )
    return "\n".join(lines)


def fetch_clips(
    client: httpx.Client, query: dict[str, Any], me: dict[str, str], scenes: set[str]
) -> list[int]:
    """GET a query's clips as the page does: each state clip and its scene (once per
    page: the browser caches it, immutable), or each MP4; the bytes of each clip."""
    sizes = []
    for c in query["clips"]:
        manifest = c.get("manifest_url")
        if manifest and manifest not in scenes:
            _request(client, "GET", manifest).raise_for_status()
            scenes.add(manifest)
        url = c.get("state_url") or c["url"]
        r = _request(client, "GET", url, headers=me)
        r.raise_for_status()
        sizes.append(len(r.content))
    return sizes


# -- the pixel teacher: answers from what the browser receives ----------------------------


def pixel_answer(
    client: httpx.Client,
    query: dict[str, Any],
    judge: PixelTeacher,
    rng: np.random.Generator,
    body: dict[str, Any],
    me: dict[str, str],
) -> StepOutcome | None:
    """Download the query's clips' videos (GET each clip's URL with the participant's
    token: a state clip's MP4 is made from its poses) and let the pixel teacher answer
    into `body`; the step it saw for a feedback query."""
    clips = []
    for c in query["clips"]:
        r = _request(client, "GET", c["url"], headers=me)
        r.raise_for_status()
        clips.append(r.content)
    if query["kind"] == "feedback":
        step = judge.step(query, clips[0])
        body["feedback"] = int(judge.feedback_teacher.feedback(step, rng))
        return step
    ans = judge.prefer(query, clips, rng)
    if ans.is_choice:
        assert ans.choice is not None
        body["preference"] = {"kind": "choice", "clip_id": query["clips"][ans.choice]["id"]}
    else:
        body["preference"] = {"kind": ans.kind}
    return None
