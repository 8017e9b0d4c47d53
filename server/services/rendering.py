"""The render worker's logic: feedback step branches (rendered ahead) and preference clips.

Simulation and encoding run outside any transaction; each finished clip is
committed on its own, so the COACH worker can promote a branch the moment it exists.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import json
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session, sessionmaker

from core.clips import FeedbackGrid, FeedbackSimulator, FilmedPreference, PreferenceSimulator
from core.render.filmer import FinishedClip
from core.render.state_clip import FORMAT_VERSION as STATE_FORMAT_VERSION
from core.render.state_clip import STATE_FPS, StateClip
from core.sysid.slices import run_slices
from core.types import Task
from server.db import transaction
from server.models import Clip, ClipBlob, ClipCacheEntry, Job, Query, StudySession, utcnow
from server.payloads import (
    ClipPart,
    ClipTruth,
    FeedbackPayload,
    FeedbackRenderJob,
    FeedbackTruth,
    PreferencePayload,
    PreferenceRenderJob,
    PreferenceTruth,
    StepOutcome,
    StepRow,
)
from server.schemas import StudyConfig
from server.services import jobs
from server.services.blobs import npy_bytes, npy_load
from server.services.coach_updates import likely_moves
from server.services.job_keys import JobKey
from server.services.streams import seq_of, stream_budget
from server.services.studies import (
    candidate_values,
    desk_height,
    episode_steps,
    study_config,
)
from server.settings import Settings
from server.statuses import (
    CONTROLLER_PENDING,
    DECIDED,
    SHOWN,
    ClipFormat,
    JobKind,
    JobOp,
    JobStatus,
    QueryKind,
    QueryStatus,
)


def clip_format(clip: FinishedClip) -> ClipFormat:
    return ClipFormat.STATE if isinstance(clip, StateClip) else ClipFormat.MP4


def store_blob(db: Session, sha256: str, data: bytes) -> None:
    """Keep a state clip's bytes under their hash; a copy another worker stored first
    wins (the same bytes either way)."""
    dialect = db.get_bind().dialect.name
    ins = pg_insert if dialect == "postgresql" else sqlite_insert
    values = {"sha256": sha256, "data": data, "created_at": utcnow()}
    db.execute(ins(ClipBlob).values(**values).on_conflict_do_nothing())


def _clip_row(db: Session, query_id: str, position: int, clip: FinishedClip) -> Clip:
    if isinstance(clip, StateClip):
        store_blob(db, clip.key, clip.data)
    return Clip(
        query_id=query_id,
        position=position,
        sha256=clip.key,
        size=clip.size,
        frames=clip.n_frames,
        fps=clip.fps,
        width=clip.width,
        height=clip.height,
        format=clip_format(clip),
    )


def live_format(cfg: StudyConfig) -> ClipFormat:
    """The format a study's participants are shown: state clips unless it asks for video."""
    return ClipFormat.STATE if cfg.clips == "browser" else ClipFormat.MP4


def feedback_grid(session: StudySession) -> FeedbackGrid:
    cfg = study_config(session.study)
    height = desk_height(session.true_phi)
    return FeedbackGrid(cfg.grid_rows, cfg.grid_cols, episode_steps(cfg), height)


def render_feedback(
    factory: sessionmaker[Session], job: Job, sim: FeedbackSimulator, controller_label: str
) -> None:
    """Render one branch of feedback query `index`: the one a 'rendering' query waits for
    (its move is decided), else, speculatively, the likeliest possible move not rendered
    yet. A speculative job renders one branch and re-enqueues itself for the next, so a
    needed job (claimed first, see `server.services.jobs.claim_render`) never waits
    behind more than one speculative branch. Only a step that directly follows the
    previous feedback step is rendered ahead (mode 'feedback'): in mode 'both' a
    preference comes in between, and the step is rendered once its move is known."""
    index = FeedbackRenderJob.model_validate(job.payload).index
    with transaction(factory) as db:
        session = db.get(StudySession, job.session_id)
        assert session is not None
        if session.controller == CONTROLLER_PENDING:
            session.controller = controller_label
        cfg = study_config(session.study)
        seq = seq_of(cfg.mode, QueryKind.FEEDBACK, index)
        grid = feedback_grid(session)
        rows, cols = cfg.grid_rows, cfg.grid_cols
        from_state: bytes | None = None
        prev_id: str | None = None
        if index == 0:
            episode, step_index = 0, 0
        else:
            prev = db.scalar(
                select(Query).where(
                    Query.session_id == session.id,
                    Query.seq == seq_of(cfg.mode, QueryKind.FEEDBACK, index - 1),
                    Query.status.in_(SHOWN),
                )
            )
            if prev is None:
                return  # the previous step is not decided yet; its promotion re-enqueues us
            prev_id = prev.id
            last = FeedbackPayload.model_validate(prev.payload)
            if last.row.done:
                episode, step_index = last.episode + 1, 0
            else:
                episode, step_index = last.episode, last.step_index + 1
                from_state = prev.sim_state
        ahead = index > 0 and seq == seq_of(cfg.mode, QueryKind.FEEDBACK, index - 1) + 1
        seed = session.seed
        session_id = session.id
        siblings = db.scalars(
            select(Query).where(Query.session_id == session_id, Query.seq == seq)
        ).all()
        if any(q.status in SHOWN for q in siblings):
            return
        waiting = [q.branch for q in siblings if q.status == QueryStatus.RENDERING]
        undecided = (QueryStatus.SPECULATIVE, QueryStatus.DISCARDED)
        have = {q.branch for q in siblings if q.status in undecided}
    if not waiting and not ahead:
        return
    state = from_state if from_state is not None else sim.initial_state(grid, seed + episode)
    s = sim.grid_state(grid, state)["state"]
    todo: list[int] = []
    if waiting:
        move = waiting[0]
    else:
        with transaction(factory) as db:
            session = db.get(StudySession, session_id)
            assert session is not None
            prev_q = db.get(Query, prev_id) if prev_id is not None else None
            todo = [m for m in likely_moves(db, session, prev_q, index, s) if m not in have]
        if not todo:
            return
        move = todo[0]
    result = sim.render_branch(grid, state, move)
    step = StepRow.model_validate(result.row)
    payload = FeedbackPayload(
        index=index, rows=rows, cols=cols, episode=episode, step_index=step_index, row=step
    )
    outcome = StepOutcome(
        entered_unwiped=step.entered_unwiped,
        revisit=step.revisit,
        wall_bump=step.wall_bump,
        step_index=step_index,
    )
    with transaction(factory) as db:
        row = db.scalar(
            select(Query).where(
                Query.session_id == session_id, Query.seq == seq, Query.branch == move
            )
        )
        if row is not None and row.status != QueryStatus.RENDERING:
            return
        others_decided = db.scalar(
            select(Query.id).where(
                Query.session_id == session_id,
                Query.seq == seq,
                Query.branch != move,
                Query.status.in_(DECIDED),
            )
        )
        if row is None:
            row = Query(
                session_id=session_id,
                seq=seq,
                branch=move,
                kind=QueryKind.FEEDBACK,
                status=QueryStatus.DISCARDED if others_decided else QueryStatus.SPECULATIVE,
            )
            db.add(row)
            promote = False
        else:
            promote = True
        if promote:
            payload.planned_state = s
        row.payload = payload.dump()
        row.truth = FeedbackTruth(step=outcome).dump()
        row.sim_state = result.post_state
        row.render_s = result.render_s
        db.flush()
        db.add(_clip_row(db, row.id, 0, result.clip))
        if promote:
            row.status = QueryStatus.READY
            row.ready_at = utcnow()
            nxt = seq_of(cfg.mode, QueryKind.FEEDBACK, index + 1)
            # Render ahead only a step that directly follows this one (see the docstring).
            if nxt == seq + 1 and index + 1 < stream_budget(
                cfg.mode, QueryKind.FEEDBACK, cfg.budget
            ):
                jobs.enqueue(
                    db,
                    JobKind.RENDER,
                    session_id,
                    JobKey.feedback_ahead(session_id, nxt),
                    FeedbackRenderJob(op=JobOp.FEEDBACK, index=index + 1).dump(),
                )
        elif not others_decided and len(todo) > 1:
            jobs.enqueue(
                db,
                JobKind.RENDER,
                session_id,
                JobKey.feedback_more(session_id, seq, len(have) + 1),
                FeedbackRenderJob(op=JobOp.FEEDBACK, index=index).dump(),
            )


# -- preference clips and the content-keyed clip cache -------------------------------------
# A preference clip is fully determined by the task, the true φ, the candidate φ the
# controller believes, the start state (the clip seed), the clip length, the policy and
# how it is filmed (camera, overlays, fps, resolution, encoder: the code and settings of
# the pipeline). `clip_key` hashes all of them, so two sessions that need the same clip
# render it once; what a query needs besides the MP4 (its outcome, its slices) is kept
# with it (`ClipCacheEntry`).

PIPELINE_PACKAGES = ("clips", "control", "envs", "policy", "render", "sim", "tasks")
"""core's packages whose code decides a preference clip's frames and outcome."""


@functools.cache
def pipeline_version() -> str:
    """A hash of the clip pipeline's code (`PIPELINE_PACKAGES`) and MuJoCo's version: a
    change to a camera, an overlay or the controller gives every clip a new key."""
    import mujoco

    h = hashlib.sha256(mujoco.__version__.encode())
    root = resources.files("core")
    for package in PIPELINE_PACKAGES:
        for path in sorted(Path(str(root / package)).rglob("*.py")):
            h.update(path.relative_to(str(root)).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


_DIGESTS: dict[tuple[Path, int, int], str] = {}
"""Checkpoint hashes by (path, mtime, size): read once per version of the file."""


_LOADED: dict[tuple[str, str], str] = {}
"""The version of the controller this process loaded, per (task, models dir)."""


def note_loaded_policy(task: str, models_dir: Path | None, label: str) -> None:
    """Record what this process's workers film `task` with (`load_or_expert`'s label):
    from then on its clips are keyed by that, not by whatever the models folder holds
    now, so checkpoints written while the server runs (`coachlab serve` pretrains in the
    background) never label clips the expert filmed, or the other way round."""
    version = _file_version(task, models_dir) if label == "pi_actual" else "expert"
    _LOADED[(task, str(models_dir))] = version


def policy_version(task: str, models_dir: Path | None) -> str:
    """Which π_actual films `task`'s clips: the one this process loaded
    (`note_loaded_policy`), else its checkpoint's hash, or 'expert'."""
    loaded = _LOADED.get((task, str(models_dir)))
    return loaded if loaded is not None else _file_version(task, models_dir)


def _file_version(task: str, models_dir: Path | None) -> str:
    from core.policy.learned import checkpoint_path

    path = checkpoint_path(task, "policy", models_dir)
    if not path.is_file():
        return "expert"
    st = path.stat()
    stamp = (path, st.st_mtime_ns, st.st_size)
    if stamp not in _DIGESTS:
        _DIGESTS[stamp] = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    return _DIGESTS[stamp]


def clip_start_seed(cfg: StudyConfig, clip_seed: int) -> int:
    """The start state a preference clip is filmed from: the query's own seed, or with
    `speed.start_states` N one of N seeded states, so sessions meet the same starts."""
    n = cfg.speed.start_states
    if n is None:
        return clip_seed
    pool = np.random.default_rng([cfg.seed or 0, 17]).integers(2**31 - 1, size=n)
    return int(pool[clip_seed % n])


def clip_key(
    settings: Settings,
    task: str,
    true_phi: float,
    candidate: float,
    start_seed: int,
    ticks: int | None,
    fmt: ClipFormat = ClipFormat.MP4,
) -> str:
    """The content key of one preference clip (see the comment above `pipeline_version`)."""
    from core.render.renderer import SERVER_FPS, SERVER_PRESET

    parts: dict[str, Any] = {
        "task": task,
        "true_phi": float(true_phi).hex(),
        "candidate": float(candidate).hex(),
        "start_seed": int(start_seed),
        "ticks": ticks,
        "policy": policy_version(task, settings.models_dir),
        "pipeline": pipeline_version(),
    }
    if fmt == ClipFormat.STATE:
        parts.update(format="state", fps=STATE_FPS, v=STATE_FORMAT_VERSION)
    else:
        parts.update(fps=SERVER_FPS, preset=SERVER_PRESET)
        parts["size"] = [settings.render_width, settings.render_height]
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class PreferenceClip:
    """One preference clip as a query stores it: the MP4's row fields, the run's outcome
    and npy slices; rendered now or taken from the cache (`cached`)."""

    sha256: str
    size: int
    frames: int
    fps: float
    width: int
    height: int
    outcome: dict[str, Any]
    slices: bytes
    cached: bool
    format: ClipFormat = ClipFormat.MP4
    data: bytes | None = None
    """A state clip's bytes, just filmed (stored as a `ClipBlob`); None for an MP4 or a
    clip from the cache (its blob is stored already)."""

    @classmethod
    def filmed(cls, c: FilmedPreference) -> PreferenceClip:
        slices = run_slices(c.run.outcome.task, c.run.observations, c.run.actions)
        return cls(
            c.clip.key,
            c.clip.size,
            c.clip.n_frames,
            c.clip.fps,
            c.clip.width,
            c.clip.height,
            c.run.outcome.to_dict(),
            npy_bytes(slices),
            cached=False,
            format=clip_format(c.clip),
            data=c.clip.data if isinstance(c.clip, StateClip) else None,
        )

    @classmethod
    def of(cls, e: ClipCacheEntry) -> PreferenceClip:
        fmt = ClipFormat(e.format)
        return cls(
            e.sha256, e.size, e.frames, e.fps, e.width, e.height, e.outcome, e.slices, True, fmt
        )


def cached_clip(db: Session, key: str) -> PreferenceClip | None:
    """The cached clip under `key` (its hit counted), or None."""
    entry = db.get(ClipCacheEntry, key)
    if entry is None:
        return None
    db.execute(
        update(ClipCacheEntry).where(ClipCacheEntry.key == key).values(hits=ClipCacheEntry.hits + 1)
    )
    return PreferenceClip.of(entry)


def remember_clip(db: Session, key: str, clip: PreferenceClip) -> None:
    """Keep a rendered clip under `key`; a clip another worker stored first wins (the
    same content either way)."""
    if clip.data is not None:
        store_blob(db, clip.sha256, clip.data)
    values = {
        "key": key,
        "sha256": clip.sha256,
        "size": clip.size,
        "frames": clip.frames,
        "fps": clip.fps,
        "width": clip.width,
        "height": clip.height,
        "outcome": clip.outcome,
        "slices": clip.slices,
        "format": clip.format,
        "hits": 0,
        "created_at": utcnow(),
    }
    dialect = db.get_bind().dialect.name
    ins = pg_insert if dialect == "postgresql" else sqlite_insert
    db.execute(ins(ClipCacheEntry).values(**values).on_conflict_do_nothing())


@dataclass(frozen=True)
class _ClipSpec:
    """What a preference query's clips are filmed from (read once per render job)."""

    qid: str
    task: Task
    true_phi: float
    values: list[float]
    shown: list[int]
    start_seed: int
    ticks: int | None
    done: set[int]
    fmt: ClipFormat

    def key(self, settings: Settings, pos: int) -> str:
        candidate = self.values[self.shown[pos]]
        return clip_key(
            settings, self.task, self.true_phi, candidate, self.start_seed, self.ticks, self.fmt
        )


def _clip_spec(session: StudySession, q: Query) -> _ClipSpec:
    assert session.true_phi is not None
    cfg = study_config(session.study)
    truth = PreferenceTruth.model_validate(q.truth)
    payload = PreferencePayload.model_validate(q.payload)
    return _ClipSpec(
        q.id,
        cfg.task,
        session.true_phi,
        candidate_values(cfg),
        list(truth.shown),
        clip_start_seed(cfg, payload.clip_seed),
        payload.clip_ticks,
        {int(k) for k in truth.parts or {}},
        live_format(cfg),
    )


def render_preference(
    factory: sessionmaker[Session],
    job: Job,
    sim: PreferenceSimulator,
    controller_label: str,
    settings: Settings,
) -> None:
    """Render a preference query's clips: all of them, or only `payload["position"]` (one
    job per clip, so idle render workers render a query's clips in parallel), each taken
    from the clip cache when it holds it. The query turns ready in the transaction that
    stores its last clip."""
    job_spec = PreferenceRenderJob.model_validate(job.payload)
    with transaction(factory) as db:
        q = db.get(Query, job_spec.query_id)
        assert q is not None
        if q.status != QueryStatus.RENDERING:
            return
        session = db.get(StudySession, q.session_id)
        assert session is not None and session.true_phi is not None
        if session.controller == CONTROLLER_PENDING:
            session.controller = controller_label
        spec = _clip_spec(session, q)
    only = job_spec.position
    todo = [p for p in range(len(spec.shown)) if (only is None or p == only)]
    for pos in (p for p in todo if p not in spec.done):
        key = spec.key(settings, pos)
        with transaction(factory) as db:
            hit = cached_clip(db, key)
        if hit is not None:
            _store_preference_clip(factory, spec, pos, hit, 0.0)
            continue
        t0 = time.perf_counter()
        candidate = spec.values[spec.shown[pos]]
        out = sim.film(spec.task, spec.true_phi, candidate, spec.start_seed, max_ticks=spec.ticks)
        clip = PreferenceClip.filmed(out)
        with transaction(factory) as db:
            remember_clip(db, key, clip)
        _store_preference_clip(factory, spec, pos, clip, time.perf_counter() - t0)


def _store_preference_clip(
    factory: sessionmaker[Session],
    spec: _ClipSpec,
    pos: int,
    clip: PreferenceClip,
    render_s: float,
) -> None:
    with transaction(factory) as db:
        q = db.get(Query, spec.qid, with_for_update=True)
        assert q is not None
        if q.status == QueryStatus.RENDERING:
            _attach_clip(db, q, spec, pos, clip, render_s)


def _attach_clip(
    db: Session, q: Query, spec: _ClipSpec, pos: int, c: PreferenceClip, render_s: float
) -> None:
    """Clip `pos` of preference query `q`; the last one turns the query ready."""
    truth = PreferenceTruth.model_validate(q.truth)
    parts = dict(truth.parts or {})
    if str(pos) in parts:
        return
    i = spec.shown[pos]
    db.add(
        Clip(
            query_id=q.id,
            position=pos,
            sha256=c.sha256,
            size=c.size,
            frames=c.frames,
            fps=c.fps,
            width=c.width,
            height=c.height,
            candidate_index=i,
            cached=c.cached,
            format=c.format,
        )
    )
    part = {
        "candidate_index": i,
        "candidate": spec.values[i],
        "outcome": c.outcome,
        "slices": base64.b64encode(c.slices).decode(),
    }
    parts[str(pos)] = ClipPart.model_validate(part)
    q.render_s = (q.render_s or 0.0) + render_s
    truth.parts = parts
    if len(parts) < len(spec.shown):
        q.truth = truth.dump()
        return
    ordered = [parts[str(p)] for p in range(len(spec.shown))]
    truth.clips = [
        ClipTruth(candidate_index=d.candidate_index, candidate=d.candidate, outcome=d.outcome)
        for d in ordered
    ]
    q.truth = truth.dump(exclude={"parts"})
    q.slices = npy_bytes(np.concatenate([npy_load(base64.b64decode(d.slices)) for d in ordered]))
    q.status = QueryStatus.READY
    q.ready_at = utcnow()


def prefill_from_cache(db: Session, session: StudySession, settings: Settings) -> int:
    """Attach cached clips to `session`'s preference queries still rendering, in the
    transaction that proposed them: a query whose clips are all cached is ready at once,
    with no render job left to run. Returns how many clips came from the cache."""
    rendering = db.scalars(
        select(Query).where(
            Query.session_id == session.id,
            Query.kind == QueryKind.PREFERENCE,
            Query.status == QueryStatus.RENDERING,
        )
    ).all()
    n = 0
    for q in rendering:
        spec = _clip_spec(session, q)
        for pos in range(len(spec.shown)):
            if pos in spec.done:
                continue
            hit = cached_clip(db, spec.key(settings, pos))
            if hit is None:
                continue
            _attach_clip(db, q, spec, pos, hit, 0.0)
            n += 1
            # Its render job has nothing left to do: done now, never claimed.
            db.execute(
                update(Job)
                .where(
                    Job.dedupe_key == JobKey.preference_clip(q.id, pos).render(),
                    Job.status == JobStatus.QUEUED,
                )
                .values(status=JobStatus.DONE, finished_at=utcnow())
            )
        if n:
            db.flush()
    return n
