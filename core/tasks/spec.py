"""What a task is, for everything above the simulation: one `TaskSpec` per task.

A task module (`core/tasks/wipe.py`, `core/tasks/push.py`) fills one in; `core.tasks`
lists them in `TASKS`. Code that differs by task reads a field of the spec instead of
branching on the task's name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from core.humans.outcomes import ClipOutcome
from core.envs import PushEnv, TaskEnv, WipeEnv
from core.sim.scene import Scene
from core.tasks.candidates import CandidateSet
from core.types import Task

Info = Mapping[str, Any]


class ClipMeter(Protocol):
    """Watches one preference clip tick by tick and says what a viewer saw in it."""

    def tick(self, env: TaskEnv, info: Info) -> bool:
        """Record one 20 Hz tick; True when the clip has shown what it needs to and ends."""
        ...

    def outcome(self) -> ClipOutcome:
        """The visible result of the ticks recorded so far (at least one)."""
        ...


@dataclass(frozen=True)
class TaskSpec:
    """Everything that differs between the tasks above the physics."""

    name: Task
    env_class: type[WipeEnv] | type[PushEnv]
    phi_option: str
    """The `reset` option that sets φ in the env."""
    phi_label: str
    """φ in words, for plots and pages."""
    phi_units: str
    candidates: Callable[[], CandidateSet]
    """The SI candidate set Φ."""
    check_phi: Callable[[float], float]
    """Returns φ as a float or raises ValueError naming the allowed range."""
    clip_ticks: int
    """The longest preference clip in 20 Hz ticks; `meter` may end it sooner."""
    meter: Callable[[TaskEnv], ClipMeter]
    """A fresh `ClipMeter` for a clip that starts from the env's current state."""
    camera: str
    """The camera preset preference clips are filmed from."""
    goal_disc: bool
    """Preference clips draw the env's `goal` as a disc on the desk (the push target is
    a marker of the scene itself)."""
    slice_fields: tuple[str, ...]
    """Observation fields a system-ID slice keeps (`core.sysid.slices`)."""
    presses: bool
    """The tool presses on the desk throughout (wipe): contact and in-band force are
    part of the task's quality, reported by `core.policy.evaluate`."""
    distance_key: str
    """The `info` key holding the task's distance to success (m)."""
    shown_force: Callable[[Scene], float]
    """The contact force the clip's force bar and tool colour show (N)."""
    nominal_force: Callable[[TaskEnv], float | None]
    """The force bar's "nominal press" mark (N), or None where there is none."""

    def make_env(self, **kwargs: Any) -> TaskEnv:
        """A fresh environment of this task (no rendering unless asked)."""
        return self.env_class(**kwargs)

    def reset_options(self, phi: float, **extra: Any) -> dict[str, Any]:
        """`reset` options that put the env's true φ at `phi`."""
        return {**extra, self.phi_option: phi}
