"""Study validation (against core's ranges), creation and listing; demo studies."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from core.planner.abstract_env import AbstractEnvConfig
from core.planner.grid import GridSpec, GridWorld
from core.tasks import candidates_for, task_spec
from core.tasks.candidates import CandidateSet
from server.models import Researcher, Study, StudySession
from server.schemas import StudyConfig, StudyCreate, StudyPublic
from server.services.crowd import platform_link


class StudyInvalid(ValueError):
    """A study config that core rejects; `.reasons` lists every problem found."""

    def __init__(self, reasons: list[str]) -> None:
        super().__init__("; ".join(reasons))
        self.reasons = reasons


def default_clip_ticks(task: str) -> int:
    """The task table's clip length: what the paper figures are measured on too."""
    return task_spec(task).clip_ticks


def episode_steps(cfg: StudyConfig) -> int:
    """Planner steps per feedback episode: the study's, else core's default (GridWorld's)."""
    if cfg.episode_steps is not None:
        return cfg.episode_steps
    return GridWorld(GridSpec.for_desk(cfg.grid_rows, cfg.grid_cols)).max_steps


def desk_height(true_phi: float | None) -> float:
    """The desk feedback steps are filmed on: the session's true φ, else (a feedback-only
    study draws none) core's default desk."""
    return float(true_phi) if true_phi is not None else AbstractEnvConfig().desk_height


def candidate_values(cfg: StudyConfig) -> list[float]:
    if cfg.candidates is None:
        return [float(v) for v in candidates_for(cfg.task).values]
    return [float(v) for v in cfg.candidates]


def validate_config(cfg: StudyConfig) -> list[str]:
    """Every reason this config cannot run (empty when it can)."""
    reasons: list[str] = []
    if cfg.mode in ("feedback", "both") and cfg.task != "wipe":
        reasons.append(f"mode={cfg.mode!r} needs task 'wipe': feedback steps wipe a grid")
    if cfg.mode in ("feedback", "both"):
        try:
            AbstractEnvConfig(rows=cfg.grid_rows, cols=cfg.grid_cols).grid_spec()
        except ValueError as err:
            reasons.append(f"grid {cfg.grid_rows}x{cfg.grid_cols}: {err}")
    values = candidate_values(cfg)
    check = task_spec(cfg.task).check_phi
    try:
        for v in values:
            check(v)
        CandidateSet(values, name="phi", units="")  # type: ignore[arg-type]
    except ValueError as err:
        reasons.append(f"candidates: {err}")
    if not 2 <= cfg.n_way <= max(2, len(values)):
        reasons.append(f"n_way={cfg.n_way} must be in 2..{len(values)} (the size of Φ)")
    if not 0.0 <= cfg.p <= 1.0:
        reasons.append(f"p={cfg.p} must be in [0, 1]")
    if cfg.true_phi.kind == "fixed":
        assert cfg.true_phi.value is not None
        try:
            check(cfg.true_phi.value)
        except ValueError as err:
            reasons.append(f"true_phi: {err}")
    if cfg.mode == "both" and cfg.budget < 2:
        reasons.append("mode='both' needs a budget of at least 2 (one of each kind)")
    return reasons


def create_study(db: Session, owner: Researcher, body: StudyCreate, is_demo: bool = False) -> Study:
    reasons = validate_config(body)
    if reasons:
        raise StudyInvalid(reasons)
    cfg = StudyConfig.model_validate(body.model_dump(exclude={"name"}))
    study = Study(
        owner_id=owner.id,
        name=body.name,
        task=body.task,
        mode=body.mode,
        config=cfg.model_dump(mode="json"),
        is_demo=is_demo,
    )
    db.add(study)
    db.flush()
    return study


def existing_study(db: Session, study_id: str) -> Study:
    """The study `study_id`, or ValueError: for callers that read the store directly
    (the command line), where there is no researcher to scope it to."""
    study = db.get(Study, study_id)
    if study is None:
        raise ValueError(f"study {study_id!r} is not in the configured database")
    return study


def study_config(study: Study) -> StudyConfig:
    return StudyConfig.model_validate(study.config)


_CONFIGS: dict[str, StudyConfig] = {}
"""Parsed configs by study id. A study's config never changes after it is created (no
route edits one), so the answer path need not load the study row and re-validate it."""


def session_config(session: StudySession) -> StudyConfig:
    """The config of `session`'s study, loading the study row only the first time."""
    cfg = _CONFIGS.get(session.study_id)
    if cfg is None:
        cfg = _CONFIGS[session.study_id] = study_config(session.study)
    return cfg


def to_public(db: Session, study: Study) -> StudyPublic:
    cfg = study_config(study)
    n = (
        db.scalar(select(func.count()).where(StudySession.held_in(study.id))) or 0
    )  # pooled sessions are nobody's yet (server.services.pool)
    return StudyPublic(
        id=study.id,
        name=study.name,
        task=cfg.task,
        mode=cfg.mode,
        config=cfg,
        candidates=candidate_values(cfg),
        is_demo=study.is_demo,
        created_at=study.created_at,
        n_sessions=n,
        join_path=f"/api/v1/studies/{study.id}/join",
        platform_link=platform_link(study.id, cfg),
    )


def list_studies(db: Session, owner: Researcher) -> Sequence[Study]:
    return db.scalars(
        select(Study).where(Study.owner_id == owner.id).order_by(Study.created_at)
    ).all()


def get_owned(db: Session, owner: Researcher, study_id: str) -> Study | None:
    study = db.get(Study, study_id)
    return study if study is not None and study.owner_id == owner.id else None
