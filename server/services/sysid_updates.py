"""The system-ID worker's logic: SI fine-tuning (Eq 2/3) per preference, then propose the next.

Each update runs inside the job's transaction: the new ModelVersion (naming its
answer, unique), the answer's applied_at, the next query it proposes, and the job's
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
from core.sysid.finetune import apply_preference
from core.sysid.models import READOUT, SIModel, anchored_estimate, pool_slices
from core.sysid.queries import AnswerModelFit, select_query
from core.sysid.slices import probe_seeds, slice_dim
from core.tasks.candidates import CandidateSet
from core.types import check_task
from server.models import Answer, Clip, Job, ModelVersion, Query, StudySession, utcnow
from server.payloads import (
    AnswerJob,
    PreferencePayload,
    PreferenceRenderJob,
    PreferenceTruth,
    SessionState,
    SIParams,
    SIRecord,
    update_job,
)
from server.schemas import StudyConfig
from server.services import jobs, preference_ahead
from server.services.blobs import npy_bytes, npy_load
from server.services.job_keys import JobKey
from server.services.known_answers import (
    catch_candidates,
    catch_clip_seed,
    query_role,
    session_length,
)
from server.services.si_start import start_model
from server.services.streams import seq_of, stream_budget
from server.services.studies import candidate_values, default_clip_ticks, study_config
from server.services.versions import latest_version, new_version
from server.settings import Settings
from server.statuses import (
    AnswerKind,
    JobKind,
    JobOp,
    ModelKind,
    QueryKind,
    QueryRole,
    QueryStatus,
    SessionStatus,
)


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


def warm_up(settings: Settings) -> None:
    """Pay an update's cold start before the first job: each task's initial SI model read
    (the pretrained checkpoint when there is one), then one Eq 2 step, its estimate, the
    weights' round trip and a query proposal on a throwaway copy, so torch's autograd,
    optimiser and serialisation are loaded when a participant's first answer arrives."""
    from core.tasks import TASKS, candidates_for

    for task in TASKS:
        values = [float(v) for v in candidates_for(task).values]
        k = len(values)
        probe = np.zeros((8, slice_dim(task)))
        model, _ = initial_si_model(task, k, probe, 0, settings)
        model = si_from_bytes(si_checkpoint(model))
        apply_preference(model, probe, [0, k - 1], PreferenceAnswer.choose(0))
        with torch.no_grad():
            belief = model.session_distribution(probe)[0].double().numpy()
        select_query(belief, values, 2, "infogain", np.random.default_rng(0), None)


def session_candidates(session: StudySession) -> CandidateSet:
    cfg = study_config(session.study)
    return CandidateSet(np.array(candidate_values(cfg)), name="phi", units="")


def _estimate(
    model: SIModel, session: StudySession, prior: list[float] | None
) -> tuple[float, list[float], list[float]]:
    """SI's estimate on the session's probe slices (the read-out anchored on `prior`, as
    every figure reads it; `prior` None: this is the first version, anchored on itself),
    the belief the next query is chosen from (the mean pool, as in Alg 2) and the prior."""
    assert session.probe_slices is not None
    cands = session_candidates(session)
    with torch.no_grad():
        logits = model.logits(npy_load(session.probe_slices))  # one pass for both pools
        belief = pool_slices(logits, "mean")[0].double().numpy()
        readout = pool_slices(logits, READOUT)[0].double().numpy()
    start = readout if prior is None else np.asarray(prior, dtype=np.float64)
    return anchored_estimate(start, readout, cands), belief.tolist(), start.tolist()


def _propose(db: Session, session: StudySession, mv: ModelVersion, index: int) -> Query | None:
    """Preference query `index`, proposed by SI version `mv`, and a render job per clip.

    Its role (`known_answers.query_role`) picks what it shows: SI's proposal (learn), the
    nearest and farthest candidates with a study-wide clip seed (practice, catch), or an
    earlier answered query's clips again (repeat: ready at once, nothing to render)."""
    cfg = study_config(session.study)
    if index >= stream_budget(cfg.mode, QueryKind.PREFERENCE, session_length(cfg)):
        return None
    rng = np.random.default_rng([session.seed, 13, index])
    earlier = _repeatable(db, session)
    role = query_role(cfg, session.seed, QueryKind.PREFERENCE, index, can_repeat=bool(earlier))
    if role == QueryRole.REPEAT:
        return _repeat(db, session, mv, index, earlier[int(rng.integers(len(earlier)))])
    if role == QueryRole.LEARN:
        shown = _shown(db, session, cfg, mv, rng)
        clip_seed = int(rng.integers(2**31 - 1))
    else:
        assert session.true_phi is not None
        shown = catch_candidates(candidate_values(cfg), session.true_phi, cfg.n_way, rng)
        clip_seed = catch_clip_seed(cfg, _known_answer_count(db, session))
    payload = PreferencePayload(
        index=index,
        n=cfg.n_way,
        clip_seed=clip_seed,
        clip_ticks=cfg.clip_ticks or default_clip_ticks(cfg.task),
    )
    q = Query(
        session_id=session.id,
        seq=seq_of(cfg.mode, QueryKind.PREFERENCE, index),
        branch=-1,
        kind=QueryKind.PREFERENCE,
        status=QueryStatus.RENDERING,
        role=role,
        model_version_id=mv.id,
        payload=payload.dump(),
        truth=PreferenceTruth(shown=shown).dump(),
    )
    db.add(q)
    db.flush()
    for pos in range(cfg.n_way):  # one job per clip: render workers share a query
        job = PreferenceRenderJob(op=JobOp.PREFERENCE, query_id=q.id, position=pos)
        jobs.enqueue(db, JobKind.RENDER, session.id, JobKey.preference_clip(q.id, pos), job.dump())
    return q


def _repeatable(db: Session, session: StudySession) -> list[Query]:
    """The session's answered learn preferences, in order: what a repeat may re-show."""
    return list(
        db.scalars(
            select(Query)
            .where(
                Query.session_id == session.id,
                Query.kind == QueryKind.PREFERENCE,
                Query.role == QueryRole.LEARN,
                Query.status == QueryStatus.ANSWERED,
            )
            .order_by(Query.seq)
        ).all()
    )


def _known_answer_count(db: Session, session: StudySession) -> int:
    """Practice and catch preferences proposed so far (numbers the next catch's clips)."""
    return len(
        db.scalars(
            select(Query.id).where(
                Query.session_id == session.id,
                Query.kind == QueryKind.PREFERENCE,
                Query.role.in_((QueryRole.CATCH, QueryRole.PRACTICE)),
            )
        ).all()
    )


def _repeat(db: Session, session: StudySession, mv: ModelVersion, index: int, src: Query) -> Query:
    """Preference query `index` showing `src`'s clips again (the same content-addressed
    files, the same order), ready at once."""
    cfg = study_config(session.study)
    payload = PreferencePayload.model_validate({**src.payload, "index": index, "repeat_of": src.id})
    q = Query(
        session_id=session.id,
        seq=seq_of(cfg.mode, QueryKind.PREFERENCE, index),
        branch=-1,
        kind=QueryKind.PREFERENCE,
        status=QueryStatus.READY,
        role=QueryRole.REPEAT,
        model_version_id=mv.id,
        payload=payload.dump(),
        truth=dict(src.truth),
        slices=src.slices,
        ready_at=utcnow(),
        render_s=0.0,
    )
    db.add(q)
    db.flush()
    for c in src.clips:
        db.add(
            Clip(
                query_id=q.id,
                position=c.position,
                sha256=c.sha256,
                size=c.size,
                frames=c.frames,
                fps=c.fps,
                width=c.width,
                height=c.height,
                candidate_index=c.candidate_index,
                format=c.format,
            )
        )
    db.flush()
    return q


def _shown(
    db: Session, session: StudySession, cfg: StudyConfig, mv: ModelVersion, rng: np.random.Generator
) -> list[int]:
    """The N candidates a query shows: core's `select_query` (uniform, from `mv`'s belief,
    or by information gain under the participant's answer model fitted so far), the same
    function an experiment's `PreferenceSession.propose` calls."""
    values = candidate_values(cfg)
    belief = np.asarray(SIParams.model_validate(mv.params).belief)
    fit = _answer_fit(db, session, values) if cfg.sampling == "infogain" else None
    return select_query(
        belief, values, cfg.n_way, cfg.sampling, rng, fit.model() if fit is not None else None
    )


def _answer_fit(db: Session, session: StudySession, values: list[float]) -> AnswerModelFit:
    """The participant's answer model refitted from the session's answered preference
    queries, in order, each under the belief of the SI version that proposed it."""
    fit = AnswerModelFit()
    rows = db.execute(
        select(Query, Answer)
        .join(Answer, Answer.query_id == Query.id)
        .where(Query.session_id == session.id, Query.kind == QueryKind.PREFERENCE)
        .order_by(Query.seq)
    ).all()
    for q, a in rows:
        asked = db.get(ModelVersion, q.model_version_id) if q.model_version_id else None
        if asked is None:
            continue
        belief = np.asarray(SIParams.model_validate(asked.params).belief)
        shown = PreferenceTruth.model_validate(q.truth).shown
        fit.update(belief, values, shown, _preference_answer(a))
    return fit


def _preference_answer(answer: Answer) -> PreferenceAnswer:
    return (
        PreferenceAnswer.choose(answer.choice)
        if answer.kind == AnswerKind.CHOICE and answer.choice is not None
        else PreferenceAnswer("tie" if answer.kind == AnswerKind.TIE else "cant_tell")
    )


def sysid_job(db: Session, job: Job, settings: Settings, probe_rollout: Any) -> None:
    """Apply a sysid job: a session's first SI version (and query), or one preference.
    `probe_rollout(task, true_phi, belief, seed, ticks)` -> slices (run by the worker);
    ticks None: the env's whole episode."""
    session = db.get(StudySession, job.session_id)
    assert session is not None and session.true_phi is not None
    payload = update_job(job.payload)
    if isinstance(payload, AnswerJob):
        _apply_preference(db, session, payload.answer_id)
    else:
        _first_version(db, session, settings, probe_rollout)
    from server.services.rendering import prefill_from_cache

    # Clips other sessions rendered already: the new query may be ready in this transaction.
    prefill_from_cache(db, session, settings)


def _first_version(
    db: Session, session: StudySession, settings: Settings, probe_rollout: Any
) -> None:
    """The session's probe slices, version 0 read on them, and the first query."""
    if latest_version(db, session.id, ModelKind.SI) is not None:
        return
    assert session.true_phi is not None
    task = check_task(study_config(session.study).task)
    cands = session_candidates(session)
    # The session's own slices: PROBE_ROLLOUTS whole episodes in the true env, the
    # controller believing the prior (the middle of Φ), as Fig 5's sessions (core.sysid.
    # slices). A clip-length probe sees mostly the approach, not the contact that tells
    # desk heights apart, and its estimate drifts.
    middle = float(cands.values[len(cands) // 2])
    probe = np.concatenate(
        [
            probe_rollout(task, session.true_phi, middle, seed, None)
            for seed in probe_seeds(session.seed)
        ]
    )
    session.probe_slices = npy_bytes(probe)
    model, label = initial_si_model(task, len(cands), probe, session.seed, settings)
    label = start_model(model, label, study_config(session.study))
    est, belief, prior = _estimate(model, session, None)
    mv = new_version(
        db,
        session,
        ModelKind.SI,
        None,
        None,
        weights=si_checkpoint(model),
        estimate=est,
        params=SIParams(belief=belief, prior=prior, origin=label).dump(),
    )
    _record_si(session, 0, est)
    preference_ahead.propose_next(db, session, mv, 0, _propose)


def _apply_preference(db: Session, session: StudySession, answer_id: str) -> None:
    """Eq 2/3 for one answer: the next version (unchanged weights when the answer says
    nothing), its estimate, and the next query."""
    answer = db.get(Answer, answer_id)
    assert answer is not None
    if db.scalar(select(ModelVersion.id).where(ModelVersion.answer_id == answer.id)):
        return
    q = db.get(Query, answer.query_id)
    assert q is not None and q.slices is not None
    parent = latest_version(db, session.id, ModelKind.SI)
    assert parent is not None and parent.weights is not None
    if q.role != QueryRole.LEARN or session.status == SessionStatus.SCREENED_OUT:
        # Kept, never learnt from: no version; the next query comes from the same one.
        if answer.applied_at is None:
            answer.applied_at = utcnow()
            nxt = PreferencePayload.model_validate(q.payload).index + 1
            preference_ahead.propose_next(db, session, parent, nxt, _propose)
        return
    model = si_from_bytes(parent.weights)
    loss = _fine_tune(session, model, answer, PreferenceTruth.model_validate(q.truth).shown)
    est, belief, prior = _estimate(model, session, SIParams.model_validate(parent.params).prior)
    mv = new_version(
        db,
        session,
        ModelKind.SI,
        parent,
        answer,
        weights=si_checkpoint(model) if loss is not None else parent.weights,
        estimate=est,
        loss=loss,
        params=SIParams(belief=belief, prior=prior, updated=loss is not None).dump(),
    )
    index = PreferencePayload.model_validate(q.payload).index
    _record_si(session, index + 1, est)
    preference_ahead.propose_next(db, session, mv, index + 1, _propose)


def _fine_tune(
    session: StudySession, model: SIModel, answer: Answer, shown: list[int]
) -> float | None:
    """`apply_preference` for `answer` on the query that showed `shown`: its loss, or None
    when the answer left the weights as they were."""
    cfg = study_config(session.study)
    pa = _preference_answer(answer)
    # As core's PreferenceSession: update on the session's own slices (its probe rollout in
    # the true env), the same slices its estimate is read from.
    assert session.probe_slices is not None
    return apply_preference(
        model,
        npy_load(session.probe_slices),
        shown,
        pa,
        loss=cfg.loss,
        p=cfg.p,
        lr=cfg.si_lr,
        bias_lr=cfg.si_bias_lr,
        max_grad_norm=cfg.si_max_grad_norm,
    )


def _record_si(session: StudySession, step: int, est: float) -> None:
    st = SessionState.model_validate(session.state or {})
    err = abs(est - session.true_phi) if session.true_phi is not None else None
    st.si = [*st.si, SIRecord(step=step, estimate=est, error=err)]
    session.state = st.dump()
