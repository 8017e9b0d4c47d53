"""A study's participant-facing texts: its own where it set them, else its task's."""

from __future__ import annotations

from core.tasks import task_spec
from server.schemas import StudyConfig, StudyTextsPublic
from server.statuses import QueryKind


def study_texts(cfg: StudyConfig) -> StudyTextsPublic:
    """Every text the participant page shows for a study of `cfg`, defaults filled in."""
    default = task_spec(cfg.task).texts
    own = cfg.texts
    return StudyTextsPublic(
        preference_question=own.preference_question or default.preference_question,
        feedback_question=own.feedback_question or default.feedback_question,
        instructions=own.instructions or default.instructions,
        good_example=own.good_example or default.good_example,
        bad_example=own.bad_example or default.bad_example,
        tutorial=cfg.tutorial,
    )


def question(cfg: StudyConfig, kind: str) -> str:
    """The question shown above a query of `kind` in a study of `cfg`."""
    texts = study_texts(cfg)
    if kind == QueryKind.FEEDBACK:
        return texts.feedback_question
    return texts.preference_question
