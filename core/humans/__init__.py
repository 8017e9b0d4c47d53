"""Simulated teachers: COACH feedback on planner steps and preferences over clips."""

from core.humans.base import (
    FEEDBACK_VALUES,
    FeedbackTeacher,
    PreferenceAnswer,
    PreferenceTeacher,
    QueryTruth,
    validate_feedback,
)
from core.humans.feedback import DelayedFeedback, ScriptedFeedbackTeacher
from core.humans.outcomes import ClipOutcome, StepOutcome
from core.humans.preference import (
    BPrefTeacher,
    ClosestCandidateTeacher,
    ScriptedPreferenceTeacher,
)
from core.humans.registry import make_feedback_teacher, make_preference_teacher

__all__ = [
    "FEEDBACK_VALUES",
    "BPrefTeacher",
    "ClipOutcome",
    "ClosestCandidateTeacher",
    "DelayedFeedback",
    "FeedbackTeacher",
    "PreferenceAnswer",
    "PreferenceTeacher",
    "QueryTruth",
    "ScriptedFeedbackTeacher",
    "ScriptedPreferenceTeacher",
    "StepOutcome",
    "make_feedback_teacher",
    "make_preference_teacher",
    "validate_feedback",
]
