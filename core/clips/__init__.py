"""The clip pipeline: what a participant is shown, defined once.

- `run_preference_clip`: π_actual believing a candidate φ_i in the true world.
- `film_planner_step`: one planner step of π_abstract, executed and filmed.
- `snapshot` / `restore`: resume a feedback episode in any process.
- `FeedbackSimulator` / `PreferenceSimulator`: what a render worker keeps alive.
"""

from core.clips.feedback import FilmedStep, film_planner_step, wiped_cells
from core.clips.filming import PreferenceCamera, StepCamera
from core.clips.preference import PreferenceRun, run_preference_clip
from core.clips.simulators import (
    BranchResult,
    FeedbackGrid,
    FeedbackSimulator,
    FilmedPreference,
    PreferenceSimulator,
    worker_renderer,
)
from core.clips.snapshot import restore, snapshot

__all__ = [
    "BranchResult",
    "FeedbackGrid",
    "FeedbackSimulator",
    "FilmedPreference",
    "FilmedStep",
    "PreferenceCamera",
    "PreferenceRun",
    "PreferenceSimulator",
    "StepCamera",
    "film_planner_step",
    "restore",
    "run_preference_clip",
    "snapshot",
    "wiped_cells",
    "worker_renderer",
]
