"""JSON column models: a stored document reads back and dumps to the very same JSON."""

from __future__ import annotations

import json
import math
import uuid
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.models import Job, ModelVersion, Query, StudySession
from server.payloads import (
    AnswerJob,
    ClipPart,
    ClipTruth,
    CoachParams,
    FeedbackPayload,
    FeedbackPlan,
    FeedbackRenderJob,
    FeedbackTruth,
    InitJob,
    PreferencePayload,
    PreferenceRenderJob,
    PreferenceTruth,
    SessionState,
    SIParams,
    SIRecord,
    StepRow,
    Stored,
    render_job,
    update_job,
)
from server.statuses import JobKind, JobOp, ModelKind, QueryKind, QueryStatus
from tests.support.server import Workers, feedback_study

ROW: dict[str, Any] = {
    "step_index": 1,
    "state": 17,
    "action": 3,
    "next_state": 22,
    "cell": [0, 1],
    "goal_cell": [0, 1],
    "entered_unwiped": True,
    "revisit": False,
    "wall_bump": False,
    "resynced": False,
    "done": False,
    "ticks": 21,
    "arrived": True,
    "mean_contact_force": 9.5,
    "max_contact_force": 12.25,
    "in_band_fraction": 1.0,
    "move_name": "right",
    "before": {"cell": [0, 0], "wiped": [[0, 0]]},
    "after": {"cell": [0, 1], "wiped": [[0, 0], [0, 1]], "coverage": 0.5},
    "episode_metrics": None,
}
FEEDBACK = {"index": 1, "rows": 2, "cols": 2, "episode": 0, "step_index": 1, "row": ROW}
STORED: list[tuple[type[Stored], dict[str, Any]]] = [
    (FeedbackPlan, {"index": 4}),
    (FeedbackPayload, FEEDBACK),
    (FeedbackPayload, {**FEEDBACK, "planned_state": 17}),
    (FeedbackTruth, {}),
    (
        FeedbackTruth,
        {"step": {"entered_unwiped": True, "revisit": False, "wall_bump": False, "step_index": 1}},
    ),
    (PreferencePayload, {"index": 0, "n": 2, "clip_seed": 123, "clip_ticks": 40}),
    (PreferenceTruth, {"shown": [2, 0]}),
    (
        PreferenceTruth,
        {
            "shown": [2, 0],
            "parts": {
                "1": {
                    "candidate_index": 0,
                    "candidate": 0.78,
                    "outcome": {"task": "wipe", "final_distance": None},
                    "slices": "AAAA",
                }
            },
        },
    ),
    (
        PreferenceTruth,
        {"shown": [1], "clips": [{"candidate_index": 1, "candidate": 0.8, "outcome": {}}]},
    ),
    (CoachParams, {"policy": {"theta": [[0.0, 1.5]], "temperature": 1.0}}),
    (CoachParams, {"policy": {"theta": [[0.0]]}, "trace": [[0.25]]}),
    (SIParams, {"belief": [0.25, 0.75], "prior": [0.3, 0.7], "origin": "pretrained"}),
    (SIParams, {"belief": [0.5, 0.5], "updated": False}),
    (SessionState, {}),
    (
        SessionState,
        {
            "coverage_by_episode": [0.75],
            "episode": 1,
            "current_coverage": None,
            "si": [{"step": 0, "estimate": 0.8, "error": 0.01}],
        },
    ),
    (InitJob, {"op": "init"}),
    (AnswerJob, {"op": "answer", "answer_id": "a1b2c3d4"}),
    (FeedbackRenderJob, {"op": "feedback", "index": 2}),
    (PreferenceRenderJob, {"op": "preference", "query_id": "q1", "position": 1}),
]


@pytest.mark.parametrize(
    ("model", "doc"), STORED, ids=[f"{m.__name__}-{i}" for i, (m, _) in enumerate(STORED)]
)
def test_stored_documents_dump_back_byte_for_byte(model: type[Stored], doc: dict[str, Any]) -> None:
    assert json.dumps(model.model_validate(doc).dump()) == json.dumps(doc)


def test_unknown_keys_and_key_order_are_kept() -> None:
    doc = {"zeta": 1, "index": 3, "alpha": {"nested": [1, 2]}}
    out = FeedbackPlan.model_validate(doc).dump()
    assert json.dumps(out) == json.dumps(doc)
    shuffled = {"row": ROW, "step_index": 1, "index": 1, "episode": 0, "cols": 2, "rows": 2}
    assert list(FeedbackPayload.model_validate(shuffled).dump()) == list(shuffled)


def test_assigned_fields_follow_the_stored_ones() -> None:
    payload = FeedbackPayload.model_validate(FEEDBACK)
    payload.planned_state = 9
    assert json.dumps(payload.dump()) == json.dumps({**FEEDBACK, "planned_state": 9})
    state = SessionState.model_validate({"episode": 2})
    state.si = [*state.si, SIRecord(step=0, estimate=0.8, error=None)]
    assert state.dump() == {"episode": 2, "si": [{"step": 0, "estimate": 0.8, "error": None}]}


def test_built_documents_have_the_shape_the_workers_wrote() -> None:
    built = FeedbackPayload(
        index=1, rows=2, cols=2, episode=0, step_index=1, row=StepRow.model_validate(ROW)
    )
    assert json.dumps(built.dump()) == json.dumps(FEEDBACK)
    assert SessionState.fresh().dump() == {
        "coverage_by_episode": [],
        "episode": 0,
        "current_coverage": None,
        "si": [],
    }
    assert FeedbackRenderJob(op=JobOp.FEEDBACK, index=1).dump() == {"op": "feedback", "index": 1}
    assert json.dumps(InitJob(op=JobOp.INIT).dump()) == '{"op": "init"}'


def test_non_finite_numbers_survive() -> None:
    part = ClipPart(
        candidate_index=0, candidate=0.7, outcome={"x": math.nan, "y": math.inf}, slices=""
    )
    assert json.dumps(part.dump()) == (
        '{"candidate_index": 0, "candidate": 0.7, "outcome": {"x": NaN, "y": Infinity}, '
        '"slices": ""}'
    )


def test_preference_truth_drops_its_parts_once_ready() -> None:
    truth = PreferenceTruth.model_validate(STORED[7][1])
    assert truth.parts is not None
    truth.clips = [
        ClipTruth(candidate_index=p.candidate_index, candidate=p.candidate, outcome=p.outcome)
        for p in truth.parts.values()
    ]
    assert truth.dump(exclude={"parts"}) == {
        "shown": [2, 0],
        "clips": [
            {
                "candidate_index": 0,
                "candidate": 0.78,
                "outcome": STORED[7][1]["parts"]["1"]["outcome"],
            }
        ],
    }


def test_job_payloads_by_op() -> None:
    assert isinstance(render_job({"op": "feedback", "index": 0}), FeedbackRenderJob)
    clip = render_job({"op": "preference", "query_id": "q"})
    assert isinstance(clip, PreferenceRenderJob) and clip.position is None
    assert isinstance(update_job({"op": "init"}), InitJob)
    answer = update_job({"op": "answer", "answer_id": "x"})
    assert isinstance(answer, AnswerJob) and answer.answer_id == "x"
    with pytest.raises(ValidationError):
        update_job({"op": "feedback", "index": 0})
    with pytest.raises(ValidationError):
        FeedbackPayload.model_validate({"index": 0})


def _doc_models(q: Query) -> tuple[type[Stored], type[Stored]]:
    if q.kind == QueryKind.PREFERENCE:
        return PreferencePayload, PreferenceTruth
    rendered = q.status != QueryStatus.RENDERING
    return (FeedbackPayload if rendered else FeedbackPlan), FeedbackTruth


def test_what_the_workers_store_reads_back_unchanged(
    client: TestClient,
    researcher: dict[str, str],
    factory: sessionmaker[Session],
    workers: Workers,
) -> None:
    """A whole session in mode 'both': every JSON document the API and the workers wrote
    loads into its model and dumps back to the same JSON, key order included."""
    body = feedback_study(
        mode="both", budget=4, clip_ticks=10, true_phi={"kind": "fixed", "value": 0.84}
    )
    study = client.post("/api/v1/studies", json=body, headers=researcher).json()
    r = client.post(f"/api/v1/studies/{study['id']}/join", json={})
    me = {"Authorization": f"Bearer {r.json()['token']}"}
    for _ in range(4):
        workers.drain()
        q = client.get("/api/v1/session/next", headers=me).json()["query"]
        answer: dict[str, Any] = {"answer_id": uuid.uuid4().hex, "query_id": q["id"]}
        if q["kind"] == "feedback":
            answer["feedback"] = 1
        else:
            answer["preference"] = {"kind": "choice", "clip_id": q["clips"][0]["id"]}
        assert client.post("/api/v1/session/answers", json=answer, headers=me).status_code == 201
    workers.drain()
    with factory() as db:
        docs: list[tuple[type[Stored], dict[str, Any]]] = []
        for query in db.scalars(select(Query)):
            payload_model, truth_model = _doc_models(query)
            docs += [(payload_model, query.payload), (truth_model, query.truth)]
        for mv in db.scalars(select(ModelVersion)):
            docs.append((CoachParams if mv.kind == ModelKind.COACH else SIParams, mv.params))
        for s in db.scalars(select(StudySession)):
            docs.append((SessionState, s.state))
        for job in db.scalars(select(Job)):
            render = job.kind == JobKind.RENDER
            typed = render_job(job.payload) if render else update_job(job.payload)
            docs.append((type(typed), job.payload))
    shapes = {(m.__name__, tuple(d)) for m, d in docs}
    step = ("index", "rows", "cols", "episode", "step_index", "row")  # mode 'both': promoted
    assert {
        ("FeedbackPayload", (*step, "planned_state")),
        ("FeedbackTruth", ("step",)),
        ("PreferencePayload", ("index", "n", "clip_seed", "clip_ticks")),
        ("PreferenceTruth", ("shown", "clips")),
        ("CoachParams", ("policy",)),
        ("SIParams", ("belief", "prior", "origin")),
        ("SIParams", ("belief", "prior", "updated")),
        ("SessionState", ("coverage_by_episode", "episode", "current_coverage", "si")),
        ("InitJob", ("op",)),
        ("AnswerJob", ("op", "answer_id")),
        ("FeedbackRenderJob", ("op", "index")),
        ("PreferenceRenderJob", ("op", "query_id", "position")),
    } <= shapes, shapes
    kinds = {m for m, _ in docs}
    assert {FeedbackPayload, PreferenceTruth, CoachParams, SIParams, SessionState} <= kinds
    for model, doc in docs:
        assert json.dumps(model.model_validate(doc).dump()) == json.dumps(doc), model
