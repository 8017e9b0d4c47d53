"""Wiping a desk with a sponge; φ is the desk height."""

from __future__ import annotations

import math

from core.envs import WipeEnv
from core.humans.outcomes import ClipOutcome
from core.sim.params import check_desk_height
from core.sim.scene import Scene
from core.tasks.candidates import desk_heights
from core.tasks.spec import ClipSpec, ContactSpec, Info, PhiSpec, TaskEnv, TaskSpec

WIPE_CLIP_TICKS = 60
"""A wipe preference clip: 3 s at 20 Hz, whatever happens (the in-band fraction and the
press force are read over the same stretch of every clip). Episodes start 1 cm above
the highest desk and descend at most 0.10 m/s, so a low desk takes up to ~1.3 s to
reach; 3 s leaves at least 1.7 s of wiping."""


def nominal_press_force(env: TaskEnv) -> float | None:
    """The expert's intended press, K_z · press depth (N): what the force bar marks."""
    k = float(env.stack.config.admittance.stiffness[2])
    return k * env.expert.press_depth if math.isfinite(k) else None


def normal_force(scene: Scene) -> float:
    """The sponge's normal force on the desk (N)."""
    return float(scene.tool_contact_force()[2])


class WipeClipMeter:
    """In-band fraction and press-force deviation, averaged over the clip's ticks."""

    def __init__(self, env: TaskEnv) -> None:
        nominal = nominal_press_force(env)
        if nominal is None or nominal <= 0:
            raise ValueError(f"a wipe clip needs a positive nominal press force, got {nominal}")
        self.nominal = nominal
        self.in_band = 0.0
        self.deviation = 0.0
        self.per_tick: list[float] = []

    def tick(self, env: TaskEnv, info: Info) -> bool:
        self.in_band += float(info["in_band_fraction"])
        self.deviation += abs(float(info["contact_force"]) - self.nominal) / self.nominal
        self.per_tick.append(float(info["in_band_fraction"]))
        return False

    def outcome(self) -> ClipOutcome:
        n = len(self.per_tick)
        if n == 0:
            raise ValueError("a clip outcome needs at least one tick")
        return ClipOutcome(
            "wipe",
            contact_in_band_fraction=min(1.0, self.in_band / n),
            force_deviation=self.deviation / n,
            frame_scores=tuple(f / n for f in self.per_tick),
        )


WIPE = TaskSpec(
    "wipe",
    WipeEnv,
    PhiSpec("desk_height", desk_heights, check_desk_height),
    ClipSpec(WIPE_CLIP_TICKS, WipeClipMeter, camera="side", goal_disc=True),
    ContactSpec(normal_force, nominal_press_force, presses=True),
    slice_fields=("tool_pos", "force", "x0"),
    distance_key="goal_distance",
)
