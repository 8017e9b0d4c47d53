"""The update workers' logic: COACH (Eq 1) per feedback, SI fine-tuning (Eq 2/3) per preference.

Each update runs inside the job's transaction: the new ModelVersion (naming its
answer, unique), the answer's applied_at, the next query it plans, and the job's
'done' commit together or not at all, so an update is applied exactly once.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import torch
from sqlalchemy import select
from sqlalchemy.orm import Session

from core.humans.base import PreferenceAnswer
from core.planner.coach import CoachConfig, coach_update
from core.planner.grid import GridSpec, GridWorld
from core.planner.policy import SoftmaxPolicy
from core.policy.tasks import check_task
from core.sysid.candidates import CandidateSet
from core.sysid.finetune import apply_preference
from core.sysid.models import SIModel
from core.sysid.slices import slice_dim
from server.models import Answer, Job, ModelVersion, Query, StudySession, utcnow
from server.services import jobs
from server.services.job_keys import JobKey
from server.services.sim import npy_bytes, npy_load
from server.services.streams import seq_of, stream_budget
from server.services.studies import candidate_values, default_clip_ticks, study_config
from server.settings import Settings
from server.statuses import (
    AnswerKind,
    JobKind,
    JobOp,
    ModelKind,
    QueryKind,
    QueryStatus,
)


def latest_version(db: Session, session_id: str, kind: ModelKind) -> ModelVersion | None:
    return db.scalar(
        select(ModelVersion)
        .where(ModelVersion.session_id == session_id, ModelVersion.kind == kind)
        .order_by(ModelVersion.number.desc())
        .limit(1)
    )


def _new_version(
    db: Session,
    session: StudySession,
    kind: ModelKind,
    parent: ModelVersion | None,
    answer: Answer | None,
    **fields: Any,
) -> ModelVersion:
    mv = ModelVersion(
        session_id=session.id,
        kind=kind,
        number=0 if parent is None else parent.number + 1,
        parent_id=None if parent is None else parent.id,
        answer_id=None if answer is None else answer.id,
        **fields,
    )
    db.add(mv)
    db.flush()
    if answer is not None:
        answer.applied_at = utcnow()
    return mv


# -- COACH ----------------------------------------------------------------------------------


def _grid(session: StudySession) -> tuple[GridSpec, int]:
    cfg = study_config(session.study)
    spec = GridSpec.for_desk(cfg.grid_rows, cfg.grid_cols)
    steps = cfg.episode_steps or 3 * spec.n_cells
    return spec, steps


def _coach_cfg(session: StudySession) -> CoachConfig:
    cfg = study_config(session.study)
    return CoachConfig(alpha=cfg.coach_alpha, trace_decay=cfg.coach_trace_decay)


def _plan(
    db: Session, session: StudySession, mv: ModelVersion, index: int, state: int
) -> Query | None:
    """Pick the move of feedback query `index` by sampling π_abstract(θ of `mv`) at `state`,
    and make that query: the pre-rendered speculative branch if there, else 'rendering'."""
    cfg = study_config(session.study)
    if index >= stream_budget(cfg.mode, QueryKind.FEEDBACK, cfg.budget):
        return None
    move = planned_move(session, SoftmaxPolicy.from_dict(mv.params["policy"]), index, state)
    seq = seq_of(cfg.mode, QueryKind.FEEDBACK, index)
    siblings = db.scalars(
        select(Query).where(Query.session_id == session.id, Query.seq == seq)
    ).all()
    chosen = None
    for q in siblings:
        if q.branch == move:
            chosen = q
        elif q.status == QueryStatus.SPECULATIVE:
            q.status = QueryStatus.DISCARDED
    now = utcnow()
    if chosen is None:
        chosen = Query(
            session_id=session.id,
            seq=seq,
            branch=move,
            kind=QueryKind.FEEDBACK,
            status=QueryStatus.RENDERING,
            model_version_id=mv.id,
            payload={"index": index},
            truth={},
        )
        db.add(chosen)
        db.flush()
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_branch(session.id, seq, move),
            {"op": JobOp.FEEDBACK, "index": index},
        )
        return chosen
    chosen.model_version_id = mv.id
    chosen.payload = {**chosen.payload, "planned_state": state}
    chosen.status = QueryStatus.READY
    chosen.ready_at = now
    db.flush()
    # The next step's state is known now: render its branches ahead of the answer.
    if index + 1 < stream_budget(cfg.mode, QueryKind.FEEDBACK, cfg.budget):
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.feedback_ahead(session.id, seq_of(cfg.mode, QueryKind.FEEDBACK, index + 1)),
            {"op": JobOp.FEEDBACK, "index": index + 1},
        )
    return chosen


def planned_move(session: StudySession, policy: SoftmaxPolicy, index: int, state: int) -> int:
    """The move feedback query `index` makes at `state` under `policy` (seeded per step,
    so the render worker can tell in advance which branch will be asked for)."""
    return policy.sample(state, np.random.default_rng([session.seed, 11, index]))


def _coach_step(
    session: StudySession, parent: ModelVersion, q: Query, feedback: int
) -> tuple[SoftmaxPolicy, np.ndarray]:
    """Eq 1 for `feedback` on feedback query `q`, from version `parent`: (policy, trace)."""
    cc = _coach_cfg(session)
    policy = SoftmaxPolicy.from_dict(parent.params["policy"])
    row = q.payload["row"]
    trace_list = parent.params.get("trace")
    trace = np.asarray(trace_list) if trace_list is not None else np.zeros_like(policy.theta)
    if q.payload["step_index"] == 0:
        trace = np.zeros_like(policy.theta)  # credit never crosses an episode boundary
    theta, trace = coach_update(
        policy.theta, trace, int(row["state"]), int(row["action"]), feedback, cc
    )
    policy.theta = theta
    return policy, trace


def likely_moves(
    db: Session, session: StudySession, prev: Query | None, index: int, state: int
) -> list[int]:
    """The moves `_plan` can pick for feedback query `index` (at `state`), likeliest first.

    Exactly the planned move when the answer to `prev` is applied or stored; else the
    move under each feedback the answer can carry (+1, 0, -1): at most three distinct
    moves, often one or two, never the fourth. Moves that more feedback values lead to
    come first, then the one of the feedback that `prev`'s visible outcome suggests
    (a step into an unwiped cell is mostly encouraged, a bump or a revisit discouraged).
    The render worker renders speculative branches in this order and no others."""
    mv = latest_version(db, session.id, ModelKind.COACH)
    if mv is None:
        return [0, 1, 2, 3]
    policy = SoftmaxPolicy.from_dict(mv.params["policy"])
    answer = (
        db.scalar(select(Answer).where(Answer.query_id == prev.id)) if prev is not None else None
    )
    if prev is None or (answer is not None and mv.answer_id == answer.id):
        return [int(planned_move(session, policy, index, state))]
    if answer is not None and answer.feedback is not None:
        known = _coach_step(session, mv, prev, answer.feedback)[0]
        return [int(planned_move(session, known, index, state))]
    votes: dict[int, int] = {}
    for f in _feedback_guesses(prev):
        pol = policy if f == 0 else _coach_step(session, mv, prev, f)[0]
        m = int(planned_move(session, pol, index, state))
        votes[m] = votes.get(m, 0) + 1
    return sorted(votes, key=lambda m: -votes[m])  # stable: ties keep the guess order


def _feedback_guesses(prev: Query) -> tuple[int, int, int]:
    """The feedback values in the order a teacher is likely to give them for `prev`."""
    step = (prev.truth or {}).get("step", {})
    if step.get("wall_bump") or step.get("revisit"):
        return (-1, 0, 1)
    if step.get("entered_unwiped"):
        return (1, 0, -1)
    return (0, 1, -1)


def next_state_after(session: StudySession, q: Query) -> int:
    """π_abstract's state for the step after feedback query `q`."""
    row = q.payload["row"]
    if row["done"]:
        spec, steps = _grid(session)
        return GridWorld(spec, (0, 0), steps).reset()
    return int(row["next_state"])


def coach_job(db: Session, job: Job, settings: Settings) -> None:
    session = db.get(StudySession, job.session_id)
    assert session is not None
    spec, steps = _grid(session)
    op = job.payload["op"]
    if op == JobOp.INIT:
        if latest_version(db, session.id, ModelKind.COACH) is not None:
            return
        n_states = GridWorld(spec, (0, 0), steps).n_states
        cc = _coach_cfg(session)
        policy = SoftmaxPolicy(n_states, temperature=cc.temperature)
        mv = _new_version(
            db, session, ModelKind.COACH, None, None, params={"policy": policy.to_dict()}
        )
        _plan(db, session, mv, 0, GridWorld(spec, (0, 0), steps).reset())
        return
    answer = db.get(Answer, job.payload["answer_id"])
    assert answer is not None
    if db.scalar(select(ModelVersion.id).where(ModelVersion.answer_id == answer.id)):
        return  # applied already (a re-delivered job): exactly once
    q = db.get(Query, answer.query_id)
    assert q is not None and answer.feedback is not None
    parent = latest_version(db, session.id, ModelKind.COACH)
    assert parent is not None
    cc = _coach_cfg(session)
    policy, trace = _coach_step(session, parent, q, answer.feedback)
    row = q.payload["row"]
    params: dict[str, Any] = {"policy": policy.to_dict()}
    if cc.trace_decay > 0:
        params["trace"] = trace.tolist()
    mv = _new_version(db, session, ModelKind.COACH, parent, answer, params=params)
    st = dict(session.state or {})
    st["current_coverage"] = row["after"]["coverage"]
    if row["done"]:
        st["coverage_by_episode"] = [*st.get("coverage_by_episode", []), row["after"]["coverage"]]
        st["episode"] = int(st.get("episode", 0)) + 1
        st["current_coverage"] = None
    session.state = st
    _plan(db, session, mv, int(q.payload["index"]) + 1, next_state_after(session, q))


# -- system identification ----------------------------------------------------------------


def si_checkpoint(model: SIModel) -> bytes:
    buf = io.BytesIO()
    torch.save(model.to_checkpoint(), buf)
    return buf.getvalue()


def si_from_bytes(b: bytes) -> SIModel:
    ckpt = torch.load(io.BytesIO(b), map_location="cpu", weights_only=False)
    return SIModel.from_checkpoint(ckpt)


def initial_si_model(
    task: str, k: int, probe: np.ndarray, seed: int, settings: Settings
) -> tuple[SIModel, str]:
    """The pretrained SI checkpoint when one fits (task, |Φ|), else a fresh model."""
    try:
        from core.policy.learned import checkpoint_path

        path = checkpoint_path(task, "si", settings.models_dir)
        if path.is_file():
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
            model = SIModel.from_checkpoint(ckpt)
            if model.num_candidates == k and model.input_dim == slice_dim(task):
                return model, "pretrained"
    except (ImportError, OSError, ValueError, KeyError, RuntimeError):
        pass
    torch.manual_seed(seed)
    model = SIModel(slice_dim(task), k)
    model.fit_normaliser(probe)
    return model, "fresh (no pretrained SI checkpoint)"


def _candidates(session: StudySession) -> CandidateSet:
    cfg = study_config(session.study)
    return CandidateSet(np.array(candidate_values(cfg)), name="phi", units="")


def _estimate(model: SIModel, session: StudySession) -> tuple[float, list[float]]:
    assert session.probe_slices is not None
    probe = npy_load(session.probe_slices)
    cands = _candidates(session)
    with torch.no_grad():
        belief = model.session_distribution(probe)[0].double().numpy()
    return cands.mean(belief), belief.tolist()


def _propose(db: Session, session: StudySession, mv: ModelVersion, index: int) -> Query | None:
    cfg = study_config(session.study)
    if index >= stream_budget(cfg.mode, QueryKind.PREFERENCE, cfg.budget):
        return None
    rng = np.random.default_rng([session.seed, 13, index])
    k = len(candidate_values(cfg))
    if cfg.sampling == "uniform":
        shown = [int(i) for i in rng.choice(k, size=cfg.n_way, replace=False)]
    else:
        probs = np.asarray(mv.params["belief"]) + 1e-6
        shown = [
            int(i) for i in rng.choice(k, size=cfg.n_way, replace=False, p=probs / probs.sum())
        ]
    seq = seq_of(cfg.mode, QueryKind.PREFERENCE, index)
    q = Query(
        session_id=session.id,
        seq=seq,
        branch=-1,
        kind=QueryKind.PREFERENCE,
        status=QueryStatus.RENDERING,
        model_version_id=mv.id,
        payload={
            "index": index,
            "n": cfg.n_way,
            "clip_seed": int(rng.integers(2**31 - 1)),
            "clip_ticks": cfg.clip_ticks or default_clip_ticks(cfg.task),
        },
        truth={"shown": shown},
    )
    db.add(q)
    db.flush()
    for pos in range(cfg.n_way):  # one job per clip: render workers share a query
        jobs.enqueue(
            db,
            JobKind.RENDER,
            session.id,
            JobKey.preference_clip(q.id, pos),
            {"op": JobOp.PREFERENCE, "query_id": q.id, "position": pos},
        )
    return q


def sysid_job(db: Session, job: Job, settings: Settings, probe_rollout: Any) -> None:
    """`probe_rollout(task, true_phi, belief, seed, ticks)` -> slices (run by the worker);
    ticks None: the env's whole episode."""
    session = db.get(StudySession, job.session_id)
    assert session is not None and session.true_phi is not None
    cfg = study_config(session.study)
    task = check_task(cfg.task)
    cands = _candidates(session)
    op = job.payload["op"]
    if op == JobOp.INIT:
        if latest_version(db, session.id, ModelKind.SI) is not None:
            return
        # The session's own slices: one whole episode in the true env, the controller
        # believing the prior (the middle of Φ), as Fig 5's sessions (core.sysid.slices.
        # rollout_slices). A clip-length probe sees mostly the approach, not the contact
        # that tells desk heights apart, and its estimate drifts.
        middle = float(cands.values[len(cands) // 2])
        probe = probe_rollout(task, session.true_phi, middle, session.seed, None)
        session.probe_slices = npy_bytes(probe)
        model, label = initial_si_model(task, len(cands), probe, session.seed, settings)
        est, belief = _estimate(model, session)
        mv = _new_version(
            db,
            session,
            ModelKind.SI,
            None,
            None,
            weights=si_checkpoint(model),
            estimate=est,
            params={"belief": belief, "origin": label},
        )
        _record_si(session, 0, est)
        _propose(db, session, mv, 0)
        return
    answer = db.get(Answer, job.payload["answer_id"])
    assert answer is not None
    if db.scalar(select(ModelVersion.id).where(ModelVersion.answer_id == answer.id)):
        return
    q = db.get(Query, answer.query_id)
    assert q is not None and q.slices is not None
    parent = latest_version(db, session.id, ModelKind.SI)
    assert parent is not None and parent.weights is not None
    model = si_from_bytes(parent.weights)
    pa = (
        PreferenceAnswer.choose(answer.choice)
        if answer.kind == AnswerKind.CHOICE and answer.choice is not None
        else PreferenceAnswer("tie" if answer.kind == AnswerKind.TIE else "cant_tell")
    )
    # As core's PreferenceSession: update on the session's own slices (its probe rollout in
    # the true env), the same slices its estimate is read from.
    assert session.probe_slices is not None
    loss = apply_preference(
        model,
        npy_load(session.probe_slices),
        q.truth["shown"],
        pa,
        loss=cfg.loss,
        p=cfg.p,
        lr=cfg.si_lr,
        max_grad_norm=cfg.si_max_grad_norm,
    )
    est, belief = _estimate(model, session)
    mv = _new_version(
        db,
        session,
        ModelKind.SI,
        parent,
        answer,
        weights=si_checkpoint(model) if loss is not None else parent.weights,
        estimate=est,
        loss=loss,
        params={"belief": belief, "updated": loss is not None},
    )
    _record_si(session, int(q.payload["index"]) + 1, est)
    _propose(db, session, mv, int(q.payload["index"]) + 1)


def _record_si(session: StudySession, step: int, est: float) -> None:
    st = dict(session.state or {})
    err = abs(est - session.true_phi) if session.true_phi is not None else None
    st["si"] = [*st.get("si", []), {"step": step, "estimate": est, "error": err}]
    session.state = st
