"""What a task is, for everything above the simulation: one `TaskSpec` per task.

A task module (`core/tasks/wipe.py`, `core/tasks/push.py`) fills one in; `core.tasks`
lists them in `TASKS`. Code that differs by task reads a field of the spec instead of
branching on the task's name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from core.envs import PushEnv, TaskEnv, WipeEnv
from core.humans.outcomes import ClipOutcome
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
class PhiSpec:
    """The task's unknown parameter φ."""

    option: str
    """The `reset` option that sets φ in the env."""
    candidates: Callable[[], CandidateSet]
    """The SI candidate set Φ."""
    check: Callable[[float], float]
    """Returns φ as a float or raises ValueError naming the allowed range."""


@dataclass(frozen=True)
class ClipSpec:
    """How a preference clip of the task runs and is filmed."""

    ticks: int
    """The longest clip in 20 Hz ticks; the meter may end it sooner."""
    meter: Callable[[TaskEnv], ClipMeter]
    """A fresh `ClipMeter` for a clip that starts from the env's current state."""
    camera: str
    """The camera preset the clip is filmed from."""
    goal_disc: bool
    """The clip draws the env's `goal` as a disc on the desk (the push target is a
    marker of the scene itself)."""


@dataclass(frozen=True)
class ContactSpec:
    """What the tool's contact means for the task."""

    shown_force: Callable[[Scene], float]
    """The contact force the force bar and the tool's colour show (N)."""
    nominal_force: Callable[[TaskEnv], float | None]
    """The force bar's "nominal press" mark (N), or None where there is none."""
    presses: bool
    """The tool presses on the desk throughout (wipe): contact and in-band force are
    part of the task's quality, reported by `core.policy.evaluate`."""


@dataclass(frozen=True)
class TaskTexts:
    """What a person is told about the task: the default wording of a study's texts
    (a study may override each one)."""

    preference_question: str
    """Asked above every preference query."""
    feedback_question: str
    """Asked above every feedback step (wipe only: the other tasks have none)."""
    instructions: str
    """What to judge, shown at the start of the tutorial."""
    good_example: str
    """The caption of the tutorial's good example."""
    bad_example: str
    """The caption of the tutorial's bad example."""


@dataclass(frozen=True)
class TaskSpec:
    """Everything that differs between the tasks above the physics."""

    name: Task
    env_class: type[WipeEnv] | type[PushEnv]
    phi: PhiSpec
    clip: ClipSpec
    contact: ContactSpec
    slice_fields: tuple[str, ...]
    """Observation fields a system-ID slice keeps (`core.sysid.slices`)."""
    distance_key: str
    """The `info` key holding the task's distance to success (m)."""
    texts: TaskTexts
    """The default question and tutorial texts a participant reads."""

    @property
    def candidates(self) -> Callable[[], CandidateSet]:
        return self.phi.candidates

    @property
    def phi_option(self) -> str:
        return self.phi.option

    @property
    def check_phi(self) -> Callable[[float], float]:
        return self.phi.check

    @property
    def clip_ticks(self) -> int:
        return self.clip.ticks

    @property
    def meter(self) -> Callable[[TaskEnv], ClipMeter]:
        return self.clip.meter

    @property
    def camera(self) -> str:
        return self.clip.camera

    def make_env(self, **kwargs: Any) -> TaskEnv:
        """A fresh environment of this task (no rendering unless asked)."""
        return self.env_class(**kwargs)

    def reset_options(self, phi: float, **extra: Any) -> dict[str, Any]:
        """`reset` options that put the env's true φ at `phi`."""
        return {**extra, self.phi.option: phi}
