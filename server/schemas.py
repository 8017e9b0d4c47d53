"""Request and response bodies (pydantic), in families: XCreate, XPublic, XsPublic."""

from __future__ import annotations

import string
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
    StrictStr,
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
ClipsMode = Literal["browser", "video"]
"""How participants see clips: 'browser' (the server simulates, the page draws body poses
with three.js; an MP4 only on demand) or 'video' (the server renders MP4s with EGL)."""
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
_OURS = (
    "control_characters",
    "blank_string",
    "datetime_out_of_range",
    "completion_url",
    "duplicate_item",
)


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
    """How each session's hidden true φ is drawn: a fixed value, uniformly over the range Φ
    covers, or ('candidates') one of Φ's values (a finite set, so sessions share clips)."""

    kind: Literal["fixed", "uniform", "candidates"] = "uniform"
    value: float | None = None

    @model_validator(mode="after")
    def _value_iff_fixed(self) -> TruePhiRule:
        if self.kind == "fixed" and self.value is None:
            raise ValueError("true_phi.kind='fixed' needs a value")
        if self.kind != "fixed" and self.value is not None:
            raise ValueError(f"true_phi.kind={self.kind!r} takes no value")
        return self


class SpeedConfig(Strict):
    """How a study avoids making participants wait (docs/server.md, "Never waiting")."""

    pool_size: int = Field(
        default=0,
        ge=0,
        le=64,
        description="Sessions kept ready ahead of joins, their first queries rendered: a "
        "join claims one and gets a query at once (0: made at the join)",
    )
    start_states: int | None = Field(
        default=None,
        ge=1,
        le=1000,
        description="Preference clips start from one of this many seeded start states "
        "(null: a fresh one per query); with true_phi 'candidates' or 'fixed', sessions "
        "then need the same clips and the clip cache renders each once",
    )
    preference_ahead: bool = Field(
        default=False,
        description="Plan and render each preference query one answer ahead, while the "
        "previous one is watched: ready at the answer, but planned without that answer "
        "when it was ready first (else replanned with it)",
    )


class QualityConfig(Strict):
    """Answer quality control (docs/quality.md): known-answer queries mixed into the
    streams and the rules that screen a session out, applied as answers arrive."""

    catch_rate: float = Field(
        default=0.0,
        ge=0,
        le=0.5,
        description="Share of queries (after practice) that are catch queries: a known "
        "answer (far-apart candidates; a wall bump or a step into an unwiped cell)",
    )
    repeat_rate: float = Field(
        default=0.0,
        ge=0,
        le=0.5,
        description="Share of preference queries that re-show an earlier one (test-retest)",
    )
    practice_feedback: int = Field(
        default=0, ge=0, le=5, description="Practice feedback steps a session opens with"
    )
    practice_preference: int = Field(
        default=0, ge=0, le=5, description="Practice preferences a session opens with"
    )
    max_failed_catches: int | None = Field(
        default=None,
        ge=1,
        le=100,
        description="Screen a session out at this many failed catches (null: never)",
    )
    min_catch_accuracy: float | None = Field(
        default=None,
        ge=0,
        le=1,
        description="Screen a session out when its catch accuracy falls below this, once "
        "it has answered `min_catches` catches (null: never)",
    )
    min_catches: int = Field(default=4, ge=1, le=100)


# Participant-facing texts: one line each, no control characters, stripped, not blank.
Question = Annotated[str, Field(min_length=1, max_length=160), AfterValidator(_name)]
Caption = Annotated[str, Field(min_length=1, max_length=300), AfterValidator(_name)]
Instructions = Annotated[str, Field(min_length=1, max_length=800), AfterValidator(_name)]


class StudyTexts(Strict):
    """What participants read, per study; a text left out is the task's default
    (`core.tasks` TaskSpec.texts, resolved by server.services.texts)."""

    preference_question: Question | None = Field(
        default=None, description="Asked above every preference query"
    )
    feedback_question: Question | None = Field(
        default=None, description="Asked above every feedback step"
    )
    instructions: Instructions | None = Field(
        default=None, description="What to judge: the tutorial's opening text"
    )
    good_example: Caption | None = Field(
        default=None, description="Caption of the tutorial's good example"
    )
    bad_example: Caption | None = Field(
        default=None, description="Caption of the tutorial's bad example"
    )


class StudyTextsPublic(BaseModel):
    """A study's texts with every default filled in: what the participant page shows."""

    preference_question: str
    feedback_question: str
    instructions: str
    good_example: str
    bad_example: str
    tutorial: bool
    """The study opens with the tutorial (instructions and the good and bad example)."""


# A study's defaults are core's (grid and episode, COACH, SI fine-tuning), never a second
# literal; a comment says where the server's differ, and why.
_GRID, _COACH, _SI = AbstractEnvConfig(), CoachConfig(), FinetuneConfig()


# -- crowd studies: recruitment platform, questionnaire, capacity (docs/studies.md) ---------

Platform = Literal["prolific", "mturk"]
PlatformCode = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]
"""A completion or screen-out code as the platforms issue them (letters, digits, _ -)."""
COMPLETION_URLS: dict[str, str] = {
    "prolific": "https://app.prolific.com/submissions/complete?cc={code}",
    "mturk": "https://www.mturk.com/mturk/externalSubmit?assignmentId={assignment_id}"
    "&completion_code={code}",
}
"""Each platform's completion URL; `{code}` and `{assignment_id}` are filled in (escaped)."""
URL_FIELDS = frozenset({"code", "assignment_id"})


def _completion_url(value: str) -> str:
    value = no_control_characters(value)
    if not value.startswith(("https://", "http://")) or " " in value:
        raise PydanticCustomError("completion_url", "must be an http(s) URL without spaces")
    try:
        names = {name for _, name, _, _ in string.Formatter().parse(value) if name is not None}
    except ValueError as err:
        raise PydanticCustomError(
            "completion_url", "has an unbalanced brace: {why}", {"why": str(err)}
        ) from None
    if "code" not in names or not names <= URL_FIELDS:
        raise PydanticCustomError(
            "completion_url",
            "must contain {code} and no placeholder but {code} and {assignment_id}",
        )
    return value


CompletionUrl = Annotated[str, Field(max_length=500), AfterValidator(_completion_url)]


class CrowdConfig(Strict):
    """A study recruited on a crowd platform: participants arrive with the platform's
    link parameters and leave through its completion URL."""

    platform: Platform
    completion_code: PlatformCode = Field(description="The code a COMPLETE session ends on")
    screen_out_code: PlatformCode = Field(
        description="The code of a session screened out (quality rules, or consent declined)"
    )
    completion_url: CompletionUrl | None = Field(
        default=None,
        description="Where a finished session goes, with {code} (and, for MTurk, "
        "{assignment_id}); default: the platform's (COMPLETION_URLS)",
    )
    store_clear_ids: bool = Field(
        default=False,
        description="Also store the platform's participant id in clear (it is always stored "
        "as an HMAC-SHA256 under the study's own salt)",
    )

    @model_validator(mode="after")
    def _distinct_codes(self) -> CrowdConfig:
        if self.completion_code == self.screen_out_code:
            raise ValueError("crowd.completion_code and crowd.screen_out_code must differ")
        return self

    @property
    def url_template(self) -> str:
        return self.completion_url or COMPLETION_URLS[self.platform]


ItemId = Annotated[str, Field(pattern=r"^[a-z][a-z0-9_]{0,39}$")]
ItemText = Annotated[str, Field(min_length=1, max_length=500), AfterValidator(_name)]
ItemLabel = Annotated[str, Field(min_length=1, max_length=80), AfterValidator(_name)]


class LikertItem(Strict):
    """A rating on 1..scale; `labels`: none, the two ends, or one per point."""

    kind: Literal["likert"]
    id: ItemId
    text: ItemText
    scale: int = Field(default=5, ge=2, le=11)
    labels: list[ItemLabel] = Field(default_factory=list)
    required: bool = True

    @model_validator(mode="after")
    def _label_count(self) -> LikertItem:
        if len(self.labels) not in (0, 2, self.scale):
            raise ValueError(
                f"likert item {self.id!r}: give 0, 2 (the ends) or {self.scale} labels, "
                f"not {len(self.labels)}"
            )
        return self


class TextItem(Strict):
    """Free text of at most `max_length` characters."""

    kind: Literal["text"]
    id: ItemId
    text: ItemText
    max_length: int = Field(default=500, ge=1, le=5000)
    required: bool = False


QuestionnaireItem = Annotated[LikertItem | TextItem, Field(discriminator="kind")]


def _unique_items(items: list[LikertItem | TextItem]) -> list[LikertItem | TextItem]:
    ids = [item.id for item in items]
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise PydanticCustomError(
            "duplicate_item", "item ids must be unique ({ids} repeated)", {"ids": ", ".join(twice)}
        )
    return items


Questionnaire = Annotated[
    list[QuestionnaireItem], Field(max_length=30), AfterValidator(_unique_items)
]


class StudyLimits(Strict):
    """Capacity of a public link (null: no limit)."""

    max_sessions: int | None = Field(
        default=None, ge=1, le=1_000_000, description="Sessions the study takes in all"
    )
    max_concurrent: int | None = Field(
        default=None, ge=1, le=100_000, description="Active sessions at one time"
    )
    idle_minutes: int = Field(
        default=60,
        ge=1,
        le=10_080,
        description="An active session with no answer (nor join) for this long no longer "
        "takes one of the max_concurrent places (a participant who walked away)",
    )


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
    clips: ClipsMode = Field(
        default="browser",
        description="'browser': the server simulates and the participant's page draws the "
        "clips (WebGL, at the screen's resolution; MP4 on demand where WebGL2 is missing); "
        "'video': the server renders every clip as an MP4",
    )
    p: float = Field(default=_SI.p, description="Encourage percentage p of Eq 2/3")
    true_phi: TruePhiRule = Field(default_factory=TruePhiRule)
    crowd: CrowdConfig | None = Field(
        default=None, description="Recruited on Prolific or MTurk (null: an open link)"
    )
    questionnaire: Questionnaire = Field(
        default_factory=list, description="Asked after the last query, before the end"
    )
    limits: StudyLimits = Field(default_factory=StudyLimits)
    # The server's own: core fixes no session length (Fig 5's sessions are 30 steps).
    budget: int = Field(default=30, ge=1, le=2000, description="Queries per session")
    loss: FinetuneLoss = _SI.loss
    # Not core's 'uniform' (Alg 2 as written): mostly-wrong uniform pairs pull SI's mass
    # away from the truth (docs/learning.md, "Candidate sampling"). 'infogain' (the tuple
    # of largest expected information gain, core.sysid.queries) reaches the floor in as
    # few answers as 'belief' or fewer in every 2-way case of `coachlab experiment
    # efficiency` (seeds 0 and 2) since the output bias takes its own step, and was ahead
    # on tuning seed 1 too (docs/learning.md, "Which candidates to ask about").
    sampling: Sampling = "infogain"
    si_lr: float = Field(default=_SI.lr, gt=0, le=10)
    si_bias_lr: float | None = Field(
        default=_SI.bias_lr,
        gt=0,
        le=100,
        description="Step size of SI's output bias (null: si_lr), as in the experiments "
        "(core.sysid.config.FinetuneConfig.bias_lr)",
    )
    si_max_grad_norm: float | None = Field(
        default=_SI.max_grad_norm,
        gt=0,
        description="Bound on one preference update's gradient norm (null: plain SGD), "
        "as in the experiments (core.sysid.finetune.FinetuneConfig.max_grad_norm)",
    )
    coach_variant: str = Field(
        default=DEFAULT_ONLINE_VARIANT,
        description="COACH variant (core.planner.coach.ONLINE_VARIANTS; 'coach' is the "
        "paper's Eq 1, 'untrained' and 'untrained_on_desk' switch COACH off); core's "
        "pick by default",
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
    speed: SpeedConfig = Field(
        default_factory=SpeedConfig,
        description="A session pool, shared start states, preference queries one answer ahead",
    )
    texts: StudyTexts = Field(
        default_factory=StudyTexts,
        description="Questions and tutorial texts participants read (default: the task's)",
    )
    tutorial: bool = Field(
        default=False,
        description="Open each session with the tutorial: what to judge, a good and a bad "
        "example (practice queries are the study's quality settings)",
    )
    si_start: Literal["pretrained", "prior"] = Field(
        default="pretrained",
        description="The first SI belief: the pretrained model's read of the session's "
        "probe slices, or the prior (uniform over Φ, so preferences have room to help)",
    )
    quality: QualityConfig = Field(
        default_factory=QualityConfig,
        description="Catch, repeat and practice queries and the exclusion rules",
    )

    @model_validator(mode="after")
    def _practice_interleaves(self) -> StudyConfig:
        q = self.quality
        if self.mode == "both" and q.practice_feedback != q.practice_preference:
            # Mode 'both' alternates the kinds: each stream must open with as many.
            raise ValueError(
                "mode='both' needs quality.practice_feedback == quality.practice_preference"
            )
        return self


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
    platform_link: str | None = None
    """A crowd study's participant link with the platform's placeholders (Prolific's
    {{%PROLIFIC_PID%}} ...), to paste into the platform; MTurk appends its own."""


class PoolPublic(BaseModel):
    """A study's pool of sessions made ahead of joins (`speed.pool_size`)."""

    size: int
    """The pool size the study keeps."""
    pooled: int
    """Sessions waiting in the pool."""
    ready: int
    """Of those, sessions whose first query is ready: a join gets a query at once."""
    clips: int
    """Preference clips of the study's sessions (pooled ones included)."""
    cached_clips: int
    """Of those, clips taken from the content-keyed clip cache instead of rendered."""
    clip_cache_hit_rate: float | None


class StudiesPublic(BaseModel):
    data: list[StudyPublic]
    count: int


# -- participants -------------------------------------------------------------------------


PlatformId = Annotated[str, Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9_.:-]+$")]
MTURK_PREVIEW = "ASSIGNMENT_ID_NOT_AVAILABLE"
"""MTurk's assignmentId while a worker only previews a HIT: nobody to make a session for."""


class Recruitment(Strict):
    """The crowd platform's link parameters, as the participant page read them: Prolific's
    PROLIFIC_PID, STUDY_ID, SESSION_ID; MTurk's workerId, hitId, assignmentId."""

    platform: Platform
    participant_id: PlatformId = Field(description="PROLIFIC_PID or workerId")
    study_id: PlatformId | None = Field(default=None, description="STUDY_ID or hitId")
    session_id: PlatformId = Field(
        description="SESSION_ID or assignmentId: one submission (resuming needs the same)"
    )

    @field_validator("session_id")
    @classmethod
    def _not_a_preview(cls, v: str) -> str:
        if v == MTURK_PREVIEW:
            raise ValueError(f"an MTurk preview (assignmentId {MTURK_PREVIEW}) cannot join")
        return v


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
    recruitment: Recruitment | None = Field(
        default=None, description="The crowd platform's link parameters (docs/studies.md)"
    )


class JoinPublic(BaseModel):
    session_id: str
    token: str
    """Bearer token for the participant endpoints; shown once, stored hashed."""
    study_id: str
    task: Task
    mode: Mode
    budget: int
    resumed: bool = False
    """A crowd participant's active session, resumed: `token` is a fresh one and the
    session's earlier token no longer works."""
    texts: StudyTextsPublic
    """What the participant page shows: questions, tutorial texts."""


class ProgressPublic(BaseModel):
    session_id: str
    study_id: str
    status: SessionStatus
    answered: int
    budget: int
    completion_code: str | None
    episode: int
    coverage_by_episode: list[float]
    completion_url: str | None = None
    """A crowd study's completion URL with its code (server.services.crowd)."""
    questionnaire_pending: bool = False
    """The study's questionnaire is still to answer: no code or URL until it is."""


class DeclineRequest(Strict):
    """A participant who declines consent (their recruitment parameters, as for a join)."""

    external_id: (
        Annotated[str, Field(max_length=200), AfterValidator(no_control_characters)] | None
    ) = None
    recruitment: Recruitment | None = None


class CompletionPublic(BaseModel):
    """Where a session ends: its status, the code to show and the URL to send the
    participant to (a crowd study's completion URL; null elsewhere)."""

    status: SessionStatus
    completion_code: str | None
    completion_url: str | None
    questionnaire_pending: bool = False


QuestionnaireValue = StrictInt | StrictStr | None


class QuestionnaireAnswers(Strict):
    answers: dict[ItemId, QuestionnaireValue] = Field(
        description="item id -> a likert rating (1..scale) or free text; null or left out "
        "for an optional item skipped"
    )


class QuestionnairePublic(BaseModel):
    items: list[QuestionnaireItem]
    answered: bool
    answers: dict[str, QuestionnaireValue] | None = None
    """What was stored (every item, null where skipped), once answered."""


class QuestionnaireStored(BaseModel):
    answers: dict[str, QuestionnaireValue]
    replayed: bool = False
    """True for a retry of the answers already stored (nothing new written)."""
    progress: ProgressPublic


class ClipPublic(BaseModel):
    id: str
    position: int
    url: str
    """The clip's MP4 (for a state clip: made from its poses when first asked for)."""
    format: Literal["mp4", "state"] = "mp4"
    state_url: str | None = None
    """A state clip's poses, which the page draws (core.render.state_clip); None for MP4s."""
    manifest_url: str | None = None
    """The scene a state clip is drawn in (core.render.manifest), immutable."""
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


class PracticeView(BaseModel):
    """A practice query's answer, for the page to give feedback on (practice only: catch
    and repeat queries look like any other to the participant)."""

    expected_clip_id: str | None = None
    """Preference: the clip to choose."""
    expected_feedback: int | None = None
    """Feedback step: the verdict to give."""
    explanation: str


class QueryPublic(BaseModel):
    id: str
    seq: int
    kind: QueryKind
    clips: list[ClipPublic]
    feedback: FeedbackView | None = None
    preference: PreferenceView | None = None
    model_version: int | None
    """Number of the model version that planned this query."""
    question: str | None = None
    """The study's question for this kind of query, shown above it."""
    role: Literal["learn", "practice"] = "learn"
    """'practice' for a tutorial query (not data); every other query reads 'learn'."""
    practice: PracticeView | None = None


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


# -- answer quality -----------------------------------------------------------------------


class EpsilonPublic(BaseModel):
    """A session's mistake rate ε: the Beta posterior's mean and 95 % interval."""

    mean: float
    low: float
    high: float
    answers: int
    """Answers that bore on it (choices, feedback steps with an obvious verdict)."""


class SessionQualityPublic(BaseModel):
    session_id: str
    status: SessionStatus
    answered: int
    """Answers that count as data (practice left out)."""
    practice_answered: int
    catches: int
    """Catch queries answered (with a known answer)."""
    catches_passed: int
    catch_accuracy: float | None
    repeats: int
    repeat_agreement: float | None
    """Share of repeats answered as the query they repeat."""
    eps: EpsilonPublic
    median_response_s: float | None
    cant_tell_share: float | None
    """Share of preference answers that were "can't tell"."""
    exclusion: str | None
    """The study's exclusion rule the session breaks, in words (None: none)."""


class StudyQualityPublic(BaseModel):
    study_id: str
    rules: QualityConfig
    alpha: float | None
    """Krippendorff's α (nominal) on the queries sessions share (None: too few)."""
    alpha_units: int
    """Shared queries α is read on (two or more sessions answered each)."""
    sessions: list[SessionQualityPublic]


# -- Session replay (the dashboard's timeline, `server.services.replay`) ---------------------


class TimelineAnswer(BaseModel):
    kind: AnswerKind
    feedback: int | None
    choice: int | None
    """Position of the chosen clip."""
    clip_id: str | None
    shown_at: datetime | None
    answered_at: datetime | None
    """Client clock, as reported."""
    response_s: float | None
    """answered_at - shown_at (the participant's own clock, so no network delay)."""


class TimelineAfter(BaseModel):
    """The session's model once the answer was applied."""

    model_version: int
    estimate: float | None
    """SI: the estimate of φ."""
    abs_error: float | None
    """SI: |estimate - true φ|."""
    coverage: float | None
    """COACH: the grid's coverage after the step."""


class TimelineEntry(BaseModel):
    query_id: str
    seq: int
    kind: QueryKind
    role: str
    """A QueryRole (only 'learn' answers feed the models)."""
    clips: list[ClipPublic]
    """As the participant got them (same URLs, same order)."""
    candidates: list[float] | None
    """Preference: the φ each clip's controller believed, in clip order (hidden from the
    participant)."""
    answer: TimelineAnswer | None
    after: TimelineAfter | None
    """None until the answer's update is applied (and for answers that feed no model)."""


class SessionTimelinePublic(BaseModel):
    session_id: str
    study_id: str
    task: Task
    status: SessionStatus
    true_phi: float | None
    entries: list[TimelineEntry]
    """Every query the participant was shown, in order."""
