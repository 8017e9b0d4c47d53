"""Request and response bodies (pydantic), in families: XCreate, XPublic, XsPublic."""

from __future__ import annotations

import unicodedata
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictInt,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from core.planner.abstract_env import AbstractEnvConfig
from core.planner.coach import DEFAULT_ONLINE_VARIANT, ONLINE_VARIANTS, CoachConfig
from core.sysid.config import FinetuneConfig, FinetuneLoss, Sampling
from core.types import Task
from server.statuses import AnswerKind, NextStatus, QueryKind, SessionStatus

Mode = Literal["feedback", "preference", "both"]
PreferenceKind = Literal["choice", "tie", "cant_tell"]
"""The AnswerKinds of a preference answer (a Literal: the request schema names them)."""
PREFERENCE_KINDS: tuple[PreferenceKind, ...] = get_args(PreferenceKind)
AnswerId = Annotated[str, Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]


# -- what a request may carry -------------------------------------------------------------
# Text and numbers that one database stores and the other refuses (PostgreSQL takes no NUL
# in a text column and no Infinity/NaN in a JSON one) are refused here, at the edge, with
# a 422 naming the field, so both backends answer alike (docs/hardening.md, "Hostile input").


def unstorable_char(value: str) -> tuple[int, str] | None:
    """(position, character) of the first control character (C0, DEL, C1: Unicode
    category Cc, NUL included) or lone surrogate (Cs: not encodable as UTF-8) in `value`."""
    for i, ch in enumerate(value):
        if unicodedata.category(ch) in ("Cc", "Cs"):
            return i, ch
    return None


def no_control_characters(value: str) -> str:
    """`value`, or a validation error ('control_characters') if it holds a character that
    `unstorable_char` finds. The message leaves the field to `error_reason`."""
    bad = unstorable_char(value)
    if bad is not None:
        raise PydanticCustomError(
            "control_characters",
            "must not contain control characters (U+{code} at position {at})",
            {"code": f"{ord(bad[1]):04X}", "at": bad[0]},
        )
    return value


def _name(value: str) -> str:
    value = no_control_characters(value).strip()
    if not value:
        raise PydanticCustomError("blank_string", "must not be empty or only whitespace")
    return value


Ident = Annotated[str, Field(min_length=1, max_length=64), AfterValidator(no_control_characters)]
"""An id a client sends back (a query's, a clip's): no control characters."""
Name = Annotated[str, Field(min_length=1, max_length=200), AfterValidator(_name)]
"""A name: no control characters, surrounding whitespace stripped, not blank."""


def _utc(value: datetime) -> datetime:
    """The same instant in UTC (a value without an offset is read as UTC)."""
    if value.tzinfo is None:
        return value.replace(tzinfo=UTC)
    try:
        return value.astimezone(UTC)
    except OverflowError:  # e.g. 0001-01-01T00:00:00+14:00 is a time in 1 BC
        raise PydanticCustomError("datetime_out_of_range", "is out of range") from None


ClientTime = Annotated[datetime, AfterValidator(_utc)]
"""A time read from the client's clock, normalised to UTC; the answer service checks it
against the query's own times (participation.check_client_times)."""


def _where(loc: Sequence[int | str]) -> str:
    """`('body', 'candidates', 1)` -> 'candidates[1]'; `('body', 'true_phi', 'value')` ->
    'true_phi.value': the field as a client wrote it."""
    out = ""
    parts = loc[1:] if len(loc) > 1 and loc[0] in ("body", "query", "path") else loc
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "the value"


_NAMED = {
    "finite_number": "must be a finite number",
    "string_unicode": "must be valid Unicode text",  # a lone surrogate (\ud800) in the JSON
}
_OURS = ("control_characters", "blank_string", "datetime_out_of_range")


def error_reason(error: Mapping[str, Any]) -> str:
    """The message of one validation error, naming the field where pydantic's does not
    ('si_lr must be a finite number', 'name must not contain control characters ...')."""
    kind = str(error.get("type"))
    where = _where(error.get("loc", ()))
    if kind in _NAMED:
        return f"{where} {_NAMED[kind]}"
    if kind in _OURS:
        return f"{where} {error.get('msg')}"
    return str(error.get("msg"))


class Strict(BaseModel):
    # Non-finite floats (NaN, Infinity, a literal such as 1e400) are refused in every body.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# -- studies ------------------------------------------------------------------------------


class TruePhiRule(Strict):
    """How each session's hidden true φ is drawn: a fixed value or uniformly over Φ."""

    kind: Literal["fixed", "uniform"] = "uniform"
    value: float | None = None

    @model_validator(mode="after")
    def _value_iff_fixed(self) -> TruePhiRule:
        if self.kind == "fixed" and self.value is None:
            raise ValueError("true_phi.kind='fixed' needs a value")
        if self.kind == "uniform" and self.value is not None:
            raise ValueError("true_phi.kind='uniform' takes no value")
        return self


# A study's defaults are core's (grid and episode, COACH, SI fine-tuning), never a second
# literal; a comment says where the server's differ, and why.
_GRID, _COACH, _SI = AbstractEnvConfig(), CoachConfig(), FinetuneConfig()


class StudyConfig(Strict):
    """Everything a study fixes besides its name; checked against core's ranges on create."""

    task: Task
    mode: Mode = "feedback"
    grid_rows: int = Field(default=_GRID.rows, description="Grid rows R (feedback steps); 2..12")
    grid_cols: int = Field(default=_GRID.cols, description="Grid columns C (feedback steps); 2..12")
    episode_steps: int | None = Field(
        default=_GRID.max_steps,
        ge=1,
        le=1000,
        description="Planner steps per episode (default 3·R·C)",
    )
    candidates: list[float] | None = Field(
        default=None,
        description="Candidate set Φ (default: the task's desk heights or cube masses)",
    )
    n_way: int = Field(default=_SI.num_shown, description="Clips per preference query (N)")
    p: float = Field(default=_SI.p, description="Encourage percentage p of Eq 2/3")
    true_phi: TruePhiRule = Field(default_factory=TruePhiRule)
    # The server's own: core fixes no session length (Fig 5's sessions are 30 steps).
    budget: int = Field(default=30, ge=1, le=2000, description="Queries per session")
    loss: FinetuneLoss = _SI.loss
    # Not core's 'uniform' (Alg 2 as written): mostly-wrong uniform pairs pull SI's mass
    # away from the truth, so the experiments, and the server, draw pairs from the belief
    # (docs/learning.md, "Candidate sampling"). 'infogain' (the tuple of largest expected
    # information gain, core.sysid.queries) measured level with it overall, so the
    # default stays 'belief' (docs/learning.md, "Which candidates to ask about").
    sampling: Sampling = "belief"
    si_lr: float = Field(default=_SI.lr, gt=0, le=10)
    si_max_grad_norm: float | None = Field(
        default=_SI.max_grad_norm,
        gt=0,
        description="Bound on one preference update's gradient norm (null: plain SGD), "
        "as in the experiments (core.sysid.finetune.FinetuneConfig.max_grad_norm)",
    )
    coach_variant: str = Field(
        default=DEFAULT_ONLINE_VARIANT,
        description="COACH variant (core.planner.coach.ONLINE_VARIANTS; 'coach' is the "
        "paper's Eq 1, 'untrained' switches COACH off); core's pick by default",
    )
    coach_alpha: float | None = Field(
        default=None, gt=0, le=100, description="COACH step size α (null: the variant's)"
    )
    coach_trace_decay: float = Field(default=_COACH.trace_decay, ge=0, lt=1)

    @field_validator("coach_variant")
    @classmethod
    def _known_coach_variant(cls, v: str) -> str:
        if v not in ONLINE_VARIANTS:
            raise ValueError(f"coach_variant must be one of {list(ONLINE_VARIANTS)}")
        return v

    clip_ticks: int | None = Field(
        default=_SI.clip_ticks,
        ge=5,
        le=400,
        description="Preference clip length in 20 Hz ticks",
    )
    seed: int | None = Field(
        default=None,
        ge=0,
        le=2**31 - 1,
        description="Reproducible sessions: the n-th session's seed derives from (seed, n) "
        "(default: a random seed per session)",
    )


class StudyCreate(StudyConfig):
    name: Name


class StudyPublic(BaseModel):
    id: str
    name: str
    task: Task
    mode: Mode
    config: StudyConfig
    candidates: list[float]
    is_demo: bool
    created_at: datetime
    n_sessions: int
    join_path: str


class StudiesPublic(BaseModel):
    data: list[StudyPublic]
    count: int


# -- participants -------------------------------------------------------------------------


class JoinRequest(Strict):
    external_id: (
        Annotated[str, Field(max_length=200), AfterValidator(no_control_characters)] | None
    ) = None
    join_key: str | None = Field(
        default=None,
        min_length=22,
        max_length=64,
        pattern=r"^[A-Za-z0-9_.:-]+$",
        description="Client-generated random key (128 bits or more, e.g. 32 hex digits): a "
        "retried join with it returns the same session and token (200) instead of a new "
        "one. It fetches the token, so keep it as secret as the token.",
    )


class JoinPublic(BaseModel):
    session_id: str
    token: str
    """Bearer token for the participant endpoints; shown once, stored hashed."""
    study_id: str
    task: Task
    mode: Mode
    budget: int


class ProgressPublic(BaseModel):
    session_id: str
    study_id: str
    status: SessionStatus
    answered: int
    budget: int
    completion_code: str | None
    episode: int
    coverage_by_episode: list[float]


class ClipPublic(BaseModel):
    id: str
    position: int
    url: str
    frames: int
    fps: float
    width: int
    height: int
    duration_s: float


class GridCellsView(BaseModel):
    cell: list[int]
    wiped: list[list[int]]


class FeedbackView(BaseModel):
    """What the grid view beside a feedback step clip shows."""

    rows: int
    cols: int
    episode: int
    step_index: int
    move: Literal["up", "down", "left", "right"]
    goal_cell: list[int]
    before: GridCellsView
    after: GridCellsView


class PreferenceView(BaseModel):
    n: int
    allowed: list[PreferenceKind]


class QueryPublic(BaseModel):
    id: str
    seq: int
    kind: QueryKind
    clips: list[ClipPublic]
    feedback: FeedbackView | None = None
    preference: PreferenceView | None = None
    model_version: int | None
    """Number of the model version that planned this query."""


class NextQueryPublic(BaseModel):
    status: NextStatus
    query: QueryPublic | None = None
    retry_after_s: float | None = None
    progress: ProgressPublic


class PreferenceIn(Strict):
    kind: PreferenceKind
    clip_id: Ident | None = Field(default=None, description="The chosen clip (kind='choice' only)")

    @model_validator(mode="after")
    def _clip_iff_choice(self) -> PreferenceIn:
        if self.kind == "choice" and not self.clip_id:
            raise ValueError("a 'choice' needs the chosen clip_id")
        if self.kind != "choice" and self.clip_id is not None:
            raise ValueError(f"a {self.kind!r} answer names no clip_id")
        return self


class AnswerCreate(Strict):
    answer_id: AnswerId = Field(description="Client-generated id: a retry with it is idempotent")
    query_id: Ident
    feedback: StrictInt | None = Field(default=None, description="COACH feedback f in {-1, 0, 1}")
    preference: PreferenceIn | None = None
    shown_at: ClientTime | None = Field(
        default=None, description="When the query was shown (client clock; stored in UTC)"
    )
    answered_at: ClientTime | None = Field(
        default=None, description="When it was answered (client clock; stored in UTC)"
    )
    playback_position_s: float | None = Field(default=None, ge=0, le=3600)

    @field_validator("feedback")
    @classmethod
    def _feedback_values(cls, v: int | None) -> int | None:
        if v is not None and v not in (-1, 0, 1):
            raise ValueError(f"feedback must be -1, 0 or 1, got {v}")
        return v

    @model_validator(mode="after")
    def _one_kind(self) -> AnswerCreate:
        if (self.feedback is None) == (self.preference is None):
            raise ValueError("give exactly one of 'feedback' or 'preference'")
        return self


class AnswerPublic(BaseModel):
    answer_id: str
    query_id: str
    session_id: str
    kind: AnswerKind
    feedback: int | None
    choice: int | None
    clip_id: str | None
    received_at: datetime
    model_version_before: int | None
    replayed: bool = False
    """True when this is a retry of an answer already stored (nothing new was written)."""
    progress: ProgressPublic


# -- researchers --------------------------------------------------------------------------


class SIPoint(BaseModel):
    step: int
    estimate: float
    error: float | None


class SessionMetrics(BaseModel):
    coverage_by_episode: list[float]
    current_episode_coverage: float | None
    si: list[SIPoint]


class SessionPublic(BaseModel):
    id: str
    study_id: str
    status: SessionStatus
    answered: int
    applied: int
    """Answers whose model update has been applied (equals `answered` once workers catch up)."""
    budget: int
    controller: str
    true_phi: float | None
    created_at: datetime
    completed_at: datetime | None
    metrics: SessionMetrics


class SessionsPublic(BaseModel):
    data: list[SessionPublic]
    count: int


class StepTruth(BaseModel):
    entered_unwiped: bool
    revisit: bool
    wall_bump: bool
    step_index: int


class ClipTruth(BaseModel):
    clip_id: str
    position: int
    candidate_index: int | None
    candidate: float | None
    outcome: dict[str, Any]


class QueryTruthPublic(BaseModel):
    """Ground truth a simulated participant judges from (researcher only)."""

    query_id: str
    session_id: str
    kind: QueryKind
    true_phi: float | None
    step: StepTruth | None = None
    clips: list[ClipTruth] = Field(default_factory=list)


class HealthPublic(BaseModel):
    status: Literal["ok"]
    database: str
    version: str


class ErrorPublic(BaseModel):
    detail: Any
