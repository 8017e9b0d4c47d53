"""Wiping a desk with a sponge; φ is the desk height."""

from __future__ import annotations

import math

from core.envs import CONTACT_MIN_FORCE, WipeEnv
from core.humans.outcomes import ClipOutcome
from core.sim.params import check_desk_height
from core.sim.scene import Scene
from core.tasks.candidates import desk_heights
from core.tasks.spec import ClipSpec, ContactSpec, Info, PhiSpec, TaskEnv, TaskSpec, TaskTexts

WIPE_CLIP_TICKS = 60
"""A wipe preference clip: 3 s at 20 Hz, whatever happens (the in-band fraction and the
press force are read over the same stretch of every clip). Episodes start 1 cm above
the highest desk and descend at most 0.10 m/s, so a low desk takes up to ~1.3 s to
reach; 3 s leaves at least 1.7 s of wiping."""


WIPE_NOMINAL_FORCE = 8.3
"""The force bar's "nominal press" mark (N): the median in-contact force of clips run
with the *true* desk height (π_actual, truths 0.777 / 0.803 / 0.846 m, clip seeds
500..503: 8.2-8.3 N). K_z · press depth = 10 N is the steady state of a long press,
but a clip's press is still building after first contact, so a mark at 10 N made the
clips of a too-low belief (pressing harder) look better than the truth's: the
visible-outcome teacher preferred candidates ~4 mm too low."""


def nominal_press_force(env: TaskEnv) -> float | None:
    """The force bar's nominal mark (N), or None for a stack that is rigid in z."""
    k = float(env.stack.config.admittance.stiffness[2])
    return WIPE_NOMINAL_FORCE if math.isfinite(k) else None


def normal_force(scene: Scene) -> float:
    """The sponge's normal force on the desk (N)."""
    return float(scene.tool_contact_force()[2])


class WipeClipMeter:
    """In-band fraction over the clip's ticks; press-force deviation over its ticks in
    contact (what the force bar shows while the sponge presses; 1 with no contact)."""

    def __init__(self, env: TaskEnv) -> None:
        nominal = nominal_press_force(env)
        if nominal is None or nominal <= 0:
            raise ValueError(f"a wipe clip needs a positive nominal press force, got {nominal}")
        self.nominal = nominal
        self.in_band = 0.0
        self.deviation = 0.0
        self.contact_ticks = 0
        self.per_tick: list[float] = []

    def tick(self, env: TaskEnv, info: Info) -> bool:
        self.in_band += float(info["in_band_fraction"])
        force = float(info["contact_force"])
        if force >= CONTACT_MIN_FORCE:
            self.deviation += abs(force - self.nominal) / self.nominal
            self.contact_ticks += 1
        self.per_tick.append(float(info["in_band_fraction"]))
        return False

    def outcome(self) -> ClipOutcome:
        n = len(self.per_tick)
        if n == 0:
            raise ValueError("a clip outcome needs at least one tick")
        return ClipOutcome(
            "wipe",
            contact_in_band_fraction=min(1.0, self.in_band / n),
            force_deviation=self.deviation / self.contact_ticks if self.contact_ticks else 1.0,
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
    texts=TaskTexts(
        preference_question="Which arm wipes with a steady, gentle press?",
        feedback_question="Is this move a good next step?",
        instructions="The robot wipes a desk with a sponge. A good wipe keeps the sponge "
        "on the desk with a gentle, steady press: the sponge shows green (the close-up at "
        "the top left shows it touching) and the force band on the right stays near 'aim'. "
        "Grey means the sponge hovers above the desk; a band far past 'aim' means it "
        "presses too hard.",
        good_example="Good: the sponge is on the desk, pressing gently (green, the band at 'aim').",
        bad_example="Bad: the sponge hovers above the desk (grey, its shadow in the "
        "close-up, the band empty). Pressing far past 'aim' is bad too.",
    ),
)
