"""High-level planner: the grid-world abstract MDP, π_abstract and COACH (paper Eq 1)."""

from core.planner.coach import CoachConfig, CoachLearner, coach_update
from core.planner.grid import (
    WIPE_REGION_X,
    WIPE_REGION_Y,
    EpisodeMetrics,
    GridSpec,
    GridTransition,
    GridWorld,
    Move,
)
from core.planner.policy import SoftmaxPolicy

__all__ = [
    "WIPE_REGION_X",
    "WIPE_REGION_Y",
    "CoachConfig",
    "CoachLearner",
    "EpisodeMetrics",
    "GridSpec",
    "GridTransition",
    "GridWorld",
    "Move",
    "SoftmaxPolicy",
    "coach_update",
]
