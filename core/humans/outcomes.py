"""What a person can see of a clip or a grid-world step: the inputs of simulated teachers.

Teachers judge these observable summaries, never the hidden φ, so a simulated
human is limited to what a real participant could read off the video.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from core.types import Task, check_task

FORCE_DEVIATION_WEIGHT = 0.1
"""Weight of the press-force deviation in a wipe clip's score (see `ClipOutcome`)."""
PUSH_GOOD_STOP = 0.0064
"""Where a good push leaves the cube: this far past the target along the push line (m).
A push clip's visible-outcome score is the cube's final distance from this point,
calibrated so that the clip run with the true mass scores best in expectation: on
tuning seed 1's worlds only (30 truths, 16 clip seeds each, π_actual) 6.4 mm zeroes the
mean bias that `coachlab experiment teacher-bias` measures. π_actual's true-mass pushes
stop 0.9 mm past the target on average there (−2.5 to +3.4 mm); the rest offsets the
wider spread, along the line and sideways, of too-heavy beliefs' pushes, which a mean
distance penalises more than too-light ones' (docs/learning.md)."""


@dataclass(frozen=True)
class ClipOutcome:
    """The visible result of one preference clip.

    Wipe clips are judged by `contact_in_band_fraction`, the fraction of time the
    sponge touches the desk with a force in [1 N, 60 N]; push clips by
    `final_distance`, the final cube-to-target distance in metres, or, when
    `final_overshoot` and `expected_overshoot` are given, the cube's distance from the
    good stop point on the push line (`PUSH_GOOD_STOP`). `frame_scores`
    optionally splits the score over frames (e.g. in-band indicator / T), which
    lets a myopic teacher (B-Pref γ < 1) weight the end of the clip more.

    `force_deviation` (wipe, optional) is the clip's mean |F_z - F_nominal| / F_nominal,
    what a person reads off the on-screen force bar against its "nominal press"
    mark. The safe band [1 N, 60 N] alone cannot tell a 1 cm error in the believed
    desk height from the truth (5 N and 15 N are both in band), so when given it
    lowers the score by FORCE_DEVIATION_WEIGHT · deviation: the band still
    dominates (a clip out of band for 10 % of the time loses as much as one
    pressing 100 % too hard), and between in-band clips the one pressing closer
    to the nominal force wins.
    """

    task: Task
    contact_in_band_fraction: float | None = None
    final_distance: float | None = None
    frame_scores: tuple[float, ...] | None = None
    force_deviation: float | None = None
    final_overshoot: float | None = None
    """Push (optional): the cube's final offset along the push line past the target (m,
    negative: stopped short), what a viewer sees of an over- or under-push."""
    expected_overshoot: float | None = None
    """Push (optional): where a good push stops along the push line (m, `PUSH_GOOD_STOP`);
    with `final_overshoot` the score is the distance from that point, not the target."""

    def __post_init__(self) -> None:
        _CHECKS[check_task(self.task)](self)
        dev = self.force_deviation
        if dev is not None and not (math.isfinite(dev) and dev >= 0.0):
            raise ValueError(f"force_deviation must be finite and >= 0, got {dev}")
        if self.frame_scores is not None:
            if len(self.frame_scores) == 0 or not all(map(math.isfinite, self.frame_scores)):
                raise ValueError(
                    f"frame_scores must be finite and non-empty, got {self.frame_scores}"
                )
            object.__setattr__(self, "frame_scores", tuple(float(s) for s in self.frame_scores))

    @property
    def score(self) -> float:
        """Higher is better: the in-band fraction (wipe, minus the weighted force deviation
        when given) or minus the final distance (push; from the good stop point when
        given)."""
        return _SCORES[self.task](self)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (what a store keeps beside a clip)."""
        return {
            "task": self.task,
            "contact_in_band_fraction": self.contact_in_band_fraction,
            "final_distance": self.final_distance,
            "frame_scores": list(self.frame_scores) if self.frame_scores is not None else None,
            "force_deviation": self.force_deviation,
            "final_overshoot": self.final_overshoot,
            "expected_overshoot": self.expected_overshoot,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ClipOutcome:
        """The inverse of `to_dict` (missing optional fields read as None)."""
        fs = d.get("frame_scores")
        return cls(
            d["task"],
            contact_in_band_fraction=d.get("contact_in_band_fraction"),
            final_distance=d.get("final_distance"),
            frame_scores=tuple(fs) if fs is not None else None,
            force_deviation=d.get("force_deviation"),
            final_overshoot=d.get("final_overshoot"),
            expected_overshoot=d.get("expected_overshoot"),
        )


def _check_wipe(o: ClipOutcome) -> None:
    f = o.contact_in_band_fraction
    if f is None or not 0.0 <= f <= 1.0:
        raise ValueError(f"wipe clip needs contact_in_band_fraction in [0, 1], got {f}")


def _check_push(o: ClipOutcome) -> None:
    d = o.final_distance
    if d is None or not (math.isfinite(d) and d >= 0.0):
        raise ValueError(f"push clip needs a finite final_distance >= 0 m, got {d}")
    if o.force_deviation is not None:
        raise ValueError(f"force_deviation is for wipe clips, got {o.force_deviation} on push")
    for name in ("final_overshoot", "expected_overshoot"):
        v = getattr(o, name)
        if v is not None and not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")


def _wipe_score(o: ClipOutcome) -> float:
    assert o.contact_in_band_fraction is not None
    penalty = 0.0 if o.force_deviation is None else o.force_deviation
    return float(o.contact_in_band_fraction) - FORCE_DEVIATION_WEIGHT * penalty


def _push_score(o: ClipOutcome) -> float:
    assert o.final_distance is not None
    d = float(o.final_distance)
    if o.final_overshoot is None or o.expected_overshoot is None:
        return -d
    along = float(o.final_overshoot)
    lateral_sq = max(0.0, d * d - along * along)
    return -math.sqrt(lateral_sq + (along - float(o.expected_overshoot)) ** 2)


_CHECKS: dict[Task, Callable[[ClipOutcome], None]] = {"wipe": _check_wipe, "push": _check_push}
_SCORES: dict[Task, Callable[[ClipOutcome], float]] = {"wipe": _wipe_score, "push": _push_score}


@dataclass(frozen=True)
class StepOutcome:
    """One grid-world step of the planner as a person watching it sees it.

    A wall bump leaves the sponge where it was and a revisit enters a wiped
    cell, so neither can coincide with entering an unwiped cell.
    """

    entered_unwiped: bool
    revisit: bool
    wall_bump: bool
    step_index: int

    def __post_init__(self) -> None:
        if self.entered_unwiped and (self.revisit or self.wall_bump):
            raise ValueError(
                f"a step cannot both enter an unwiped cell and be a revisit/wall bump: {self}"
            )
        if self.step_index < 0:
            raise ValueError(f"step_index must be >= 0, got {self.step_index}")
