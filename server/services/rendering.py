"""The render worker's logic: feedback step branches (rendered ahead) and preference clips.

Simulation and encoding run outside any transaction; each finished clip is
committed on its own, so the COACH worker can promote a branch the moment it exists.
"""

from __future__ import annotations

import base64
import time

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from core.clips import FeedbackGrid, FeedbackSimulator, FilmedPreference, PreferenceSimulator
from core.render.encode import Clip as RenderedClip
from core.sysid.slices import run_slices
from server.db import transaction
from server.models import Clip, Job, Query, StudySession, utcnow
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
from server.statuses import (
    CONTROLLER_PENDING,
    DECIDED,
    SHOWN,
    JobKind,
    JobOp,
    QueryKind,
    QueryStatus,
)


def _clip_row(
    query_id: str, position: int, clip: RenderedClip, candidate_index: int | None = None
) -> Clip:
    return Clip(
        query_id=query_id,
        position=position,
        sha256=clip.key,
        size=clip.path.stat().st_size,
        frames=clip.n_frames,
        fps=clip.fps,
        width=clip.width,
        height=clip.height,
        candidate_index=candidate_index,
    )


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
        db.add(_clip_row(row.id, 0, result.clip))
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


def render_preference(
    factory: sessionmaker[Session], job: Job, sim: PreferenceSimulator, controller_label: str
) -> None:
    """Render a preference query's clips: all of them, or only `payload["position"]` (one
    job per clip, so idle render workers render a query's clips in parallel). The query
    turns ready in the transaction that stores its last clip."""
    spec = PreferenceRenderJob.model_validate(job.payload)
    with transaction(factory) as db:
        q = db.get(Query, spec.query_id)
        assert q is not None
        if q.status != QueryStatus.RENDERING:
            return
        session = db.get(StudySession, q.session_id)
        assert session is not None and session.true_phi is not None
        if session.controller == CONTROLLER_PENDING:
            session.controller = controller_label
        cfg = study_config(session.study)
        values = candidate_values(cfg)
        truth = PreferenceTruth.model_validate(q.truth)
        payload = PreferencePayload.model_validate(q.payload)
        shown, seed, ticks = list(truth.shown), payload.clip_seed, payload.clip_ticks
        true_phi, task, qid = session.true_phi, cfg.task, q.id
        done = {int(k) for k in truth.parts or {}}
    only = spec.position
    todo = [p for p in range(len(shown)) if (only is None or p == only) and p not in done]
    for pos in todo:
        t0 = time.perf_counter()
        out = sim.film(task, true_phi, values[shown[pos]], seed, max_ticks=ticks)
        _store_preference_clip(factory, qid, pos, shown, values, out, time.perf_counter() - t0)


def _store_preference_clip(
    factory: sessionmaker[Session],
    qid: str,
    pos: int,
    shown: list[int],
    values: list[float],
    c: FilmedPreference,
    render_s: float,
) -> None:
    slices = run_slices(c.run.outcome.task, c.run.observations, c.run.actions)
    with transaction(factory) as db:
        q = db.get(Query, qid, with_for_update=True)
        assert q is not None
        truth = PreferenceTruth.model_validate(q.truth)
        parts = dict(truth.parts or {})
        if q.status != QueryStatus.RENDERING or str(pos) in parts:
            return
        i = shown[pos]
        db.add(_clip_row(q.id, pos, c.clip, i))
        part = {
            "candidate_index": i,
            "candidate": values[i],
            "outcome": c.run.outcome.to_dict(),
            "slices": base64.b64encode(npy_bytes(slices)).decode(),
        }
        parts[str(pos)] = ClipPart.model_validate(part)
        q.render_s = (q.render_s or 0.0) + render_s
        truth.parts = parts
        if len(parts) < len(shown):
            q.truth = truth.dump()
            return
        ordered = [parts[str(p)] for p in range(len(shown))]
        truth.clips = [
            ClipTruth(candidate_index=d.candidate_index, candidate=d.candidate, outcome=d.outcome)
            for d in ordered
        ]
        q.truth = truth.dump(exclude={"parts"})
        q.slices = npy_bytes(
            np.concatenate([npy_load(base64.b64decode(d.slices)) for d in ordered])
        )
        q.status = QueryStatus.READY
        q.ready_at = utcnow()
