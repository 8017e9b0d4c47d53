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
from core.planner.online import PlannedMove, apply_feedback_row, plan_next_move
from core.planner.policy import SoftmaxPolicy

# The simulation-backed parts import MuJoCo/torch, so they are not re-exported here:
#   core.planner.abstract_env   AbstractEnv, AbstractEnvConfig, controller_by_name
#   core.planner.hierarchical   HierarchicalConfig, train_hierarchical
#   core.planner.flat_baseline  FlatConfig, FlatWipeTask, train_flat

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
    "PlannedMove",
    "SoftmaxPolicy",
    "apply_feedback_row",
    "coach_update",
    "plan_next_move",
]
