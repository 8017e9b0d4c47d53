"""Pushing a 50 mm cube to a target; φ is the cube's mass."""

from __future__ import annotations

import numpy as np

from core.envs import PushEnv
from core.humans.outcomes import PUSH_GOOD_STOP, ClipOutcome
from core.sim.params import check_cube_mass
from core.sim.scene import Scene
from core.tasks.candidates import cube_masses
from core.tasks.spec import ClipSpec, ContactSpec, Info, PhiSpec, TaskEnv, TaskSpec, TaskTexts

PUSH_CLIP_TICKS = 200
"""The longest push preference clip (10 s, a whole episode)."""
PUSH_MOVED = 0.005
"""A push clip can end once the cube has moved this far from its start (m)..."""
PUSH_REST_TICKS = 10
"""... and the tool and cube have then stood still for this many ticks (0.5 s)..."""
PUSH_REST_TOOL_STEP = 2.5e-4
"""... the tool moving less than this per tick (m, 5 mm/s)..."""
PUSH_REST_CUBE_STEP = 1e-4
"""... and the cube less than this per tick (m, 2 mm/s)."""


def contact_force(scene: Scene) -> float:
    """The magnitude of the pusher's contact force (N)."""
    return float(np.linalg.norm(scene.tool_contact_force()))


class PushClipMeter:
    """Final cube-to-target distance; the clip ends once the cube was pushed and rests.

    A viewer judges the mass by where the cube stops, so a clip runs past success (a
    push that is about to overshoot keeps going) until robot and cube stand still.
    """

    def __init__(self, env: TaskEnv) -> None:
        if not isinstance(env, PushEnv):
            raise TypeError(f"a push clip needs a PushEnv, got {type(env).__name__}")
        self.target = env.target.copy()
        self.per_tick: list[float] = []
        self.distance = float("nan")
        self.overshoot = 0.0
        self.still = 0
        self.cube_start: np.ndarray | None = None
        self.tool_prev: np.ndarray | None = None
        self.cube_prev: np.ndarray | None = None

    def tick(self, env: TaskEnv, info: Info) -> bool:
        self.distance = float(info["cube_distance"])
        self.per_tick.append(-self.distance)
        tool, cube = env.scene.tool_pos.copy(), env.scene.cube_pos.copy()
        if self.cube_start is None:
            self.cube_start = cube
        line = self.target - self.cube_start[:2]
        norm = float(np.linalg.norm(line))
        if norm > 1e-9:
            self.overshoot = float((cube[:2] - self.target) @ (line / norm))
        if self.tool_prev is not None and self.cube_prev is not None:
            resting = (
                float(np.linalg.norm(tool - self.tool_prev)) < PUSH_REST_TOOL_STEP
                and float(np.linalg.norm(cube - self.cube_prev)) < PUSH_REST_CUBE_STEP
            )
            moved = float(np.linalg.norm(cube[:2] - self.cube_start[:2])) > PUSH_MOVED
            self.still = self.still + 1 if resting and moved else 0
        self.tool_prev, self.cube_prev = tool, cube
        return self.still >= PUSH_REST_TICKS

    def outcome(self) -> ClipOutcome:
        if not self.per_tick:
            raise ValueError("a clip outcome needs at least one tick")
        return ClipOutcome(
            "push",
            final_distance=self.distance,
            frame_scores=tuple(self.per_tick),
            final_overshoot=self.overshoot,
            expected_overshoot=PUSH_GOOD_STOP,
        )


# Push has no nominal press: the force bar shows the pushing force alone.
PUSH = TaskSpec(
    "push",
    PushEnv,
    PhiSpec("cube_mass", cube_masses, check_cube_mass),
    ClipSpec(PUSH_CLIP_TICKS, PushClipMeter, camera="push", goal_disc=False),
    ContactSpec(contact_force, lambda env: None, presses=False),
    slice_fields=("tool_pos", "force", "x0", "cube_xy"),
    distance_key="cube_distance",
    texts=TaskTexts(
        preference_question="Which arm pushes the cube closest to the green target?",
        feedback_question="Is this move a good next step?",
        instructions="The robot pushes a cube towards a green target on the desk (the "
        "close-up at the top left shows both from above). A good push leaves the cube "
        "resting on the target: not stopping short of it, not sliding past it.",
        good_example="Good: the cube comes to rest on the green target.",
        bad_example="Bad: the cube stops short of the target or slides past it.",
    ),
)
