"""What the store's JSON columns hold, as pydantic models: validated on read, dumped on write.

Read a column with `Model.model_validate(row.column)`, write it with `row.column =
model.dump()`. A dump holds exactly the keys the model was read or built with (plus
those assigned since), in that order, with unknown keys kept: a row read and written
back is unchanged, and rows stored before a field was declared still load.

Dicts whose shape belongs to core stay dicts: `SoftmaxPolicy.to_dict()` (COACH params)
and `ClipOutcome.to_dict()` (a preference clip's outcome) are read back by core itself.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Self

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ModelWrapValidatorHandler,
    PrivateAttr,
    SerializerFunctionWrapHandler,
    TypeAdapter,
    model_serializer,
    model_validator,
)

from server.statuses import JobOp


class Stored(BaseModel):
    """A JSON column's document: dumps back the keys it was given, in the order given."""

    model_config = ConfigDict(extra="allow", ser_json_inf_nan="constants")
    _order: tuple[str, ...] = PrivateAttr(default=())

    @model_validator(mode="wrap")
    @classmethod
    def _remember_order(cls, data: Any, handler: ModelWrapValidatorHandler[Self]) -> Self:
        doc = handler(data)
        if isinstance(data, dict):
            doc._order = tuple(data)
        return doc

    @model_serializer(mode="wrap")
    def _in_given_order(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out: dict[str, Any] = handler(self)
        rank = {k: i for i, k in enumerate(self._order)}
        return dict(sorted(out.items(), key=lambda kv: rank.get(kv[0], len(rank))))

    def dump(self, exclude: set[str] | None = None) -> dict[str, Any]:
        """The column's JSON: the keys read or set (unset defaults left out)."""
        return self.model_dump(mode="json", exclude_unset=True, exclude=exclude)


# -- Query.payload / Query.truth: feedback steps --------------------------------------------


class GridCells(Stored):
    """The grid beside a step's clip: the sponge's cell and the wiped cells."""

    cell: list[int]
    wiped: list[list[int]]


class GridAfter(GridCells):
    """The grid after the step, with its coverage."""

    coverage: float
    """The fraction of cells wiped."""


class StepRow(Stored):
    """A rendered planner step: core's `AbstractStep.to_row()` plus the grid view (before,
    after) the render worker adds; the fields the server reads are declared."""

    state: int
    """π_abstract's state before the step."""
    action: int
    next_state: int
    done: bool
    """The step ended its episode."""
    goal_cell: list[int]
    entered_unwiped: bool
    revisit: bool
    wall_bump: bool
    move_name: Literal["up", "down", "left", "right"]
    before: GridCells
    after: GridAfter


class FeedbackPlan(Stored):
    """A feedback query planned but not rendered yet (status rendering)."""

    index: int
    """Position in the session's feedback stream."""


class FeedbackPayload(FeedbackPlan):
    """A rendered feedback step."""

    rows: int
    cols: int
    episode: int
    step_index: int
    """The step's position in its episode."""
    row: StepRow
    planned_state: int | None = None
    """Set once an update picked this branch: the state its move was sampled at."""


class StepOutcome(Stored):
    """What a simulated teacher judges a step by (hidden from participants)."""

    entered_unwiped: bool
    revisit: bool
    wall_bump: bool
    step_index: int


class FeedbackTruth(Stored):
    step: StepOutcome | None = None
    """None while the step is planned but not rendered."""


# -- Query.payload / Query.truth: preferences ------------------------------------------------


class PreferencePayload(Stored):
    index: int
    """Position in the session's preference stream."""
    n: int
    """Clips shown (N)."""
    clip_seed: int
    clip_ticks: int


class ClipTruth(Stored):
    """A rendered preference clip's hidden truth."""

    candidate_index: int
    """The index into Φ the controller believed."""
    candidate: float
    outcome: dict[str, Any]
    """core's ClipOutcome.to_dict()."""


class ClipPart(ClipTruth):
    """A clip stored while its query's other clips still render, with its slices."""

    slices: str
    """base64 of the npy bytes of the clip's trajectory slices."""


class PreferenceTruth(Stored):
    shown: list[int]
    """Indices into Φ of the clips, in position order."""
    parts: dict[str, ClipPart] | None = None
    """While rendering: the clips stored so far, by position."""
    clips: list[ClipTruth] | None = None
    """Once ready: every clip's truth, in position order."""


# -- ModelVersion.params ---------------------------------------------------------------------


class CoachParams(Stored):
    policy: dict[str, Any]
    """core's SoftmaxPolicy.to_dict()."""
    trace: list[Any] | None = None
    """The eligibility trace (θ's shape), kept only when it decays (trace_decay > 0)."""


class SIParams(Stored):
    belief: list[float]
    """The model's distribution over Φ on the session's own slices, averaged over them:
    what the next query is chosen from (the version's estimate is the read-out,
    `core.sysid.models.READOUT`, anchored as `core.sysid.models.anchored_estimate`)."""
    prior: list[float] | None = None
    """The first version's read-out on the probe slices, carried to every later version:
    what its estimate is anchored on. None on versions stored before anchoring (their
    estimate is their read-out's mean; a version after one anchors on itself)."""
    origin: str | None = None
    """First version only: where the weights came from."""
    updated: bool | None = None
    """Later versions: whether the answer changed the weights (a tie may not)."""


# -- StudySession.state ----------------------------------------------------------------------


class SIRecord(Stored):
    step: int
    estimate: float
    error: float | None


class SessionState(Stored):
    """A session's progress bookkeeping."""

    coverage_by_episode: list[float] = Field(default_factory=list)
    episode: int = 0
    current_coverage: float | None = None
    """The episode under way (None between episodes)."""
    si: list[SIRecord] = Field(default_factory=list)

    @classmethod
    def fresh(cls) -> SessionState:
        """A new session's state: every key written."""
        return cls(coverage_by_episode=[], episode=0, current_coverage=None, si=[])


# -- Job.payload -----------------------------------------------------------------------------


class InitJob(Stored):
    """A session's first model version of a stream (coach or sysid)."""

    op: Literal[JobOp.INIT]


class AnswerJob(Stored):
    """Apply one answer (coach or sysid)."""

    op: Literal[JobOp.ANSWER]
    answer_id: str


class FeedbackRenderJob(Stored):
    op: Literal[JobOp.FEEDBACK]
    index: int


class PreferenceRenderJob(Stored):
    op: Literal[JobOp.PREFERENCE]
    query_id: str
    position: int | None = None
    """One clip of the query; None: all of them."""


UpdateJob = Annotated[InitJob | AnswerJob, Field(discriminator="op")]
RenderJob = Annotated[FeedbackRenderJob | PreferenceRenderJob, Field(discriminator="op")]
_UPDATE_JOB: TypeAdapter[InitJob | AnswerJob] = TypeAdapter(UpdateJob)
_RENDER_JOB: TypeAdapter[FeedbackRenderJob | PreferenceRenderJob] = TypeAdapter(RenderJob)


def update_job(payload: dict[str, Any]) -> InitJob | AnswerJob:
    return _UPDATE_JOB.validate_python(payload)


def render_job(payload: dict[str, Any]) -> FeedbackRenderJob | PreferenceRenderJob:
    return _RENDER_JOB.validate_python(payload)
