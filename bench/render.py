"""Render benchmark: frames/s, 3 s clip time (sim + render + H.264) at 320x240 and 640x480,
and the CPU cost of one server clip (a preference clip and a feedback branch)."""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

from bench.render_clips import benchmark_render
from core.tasks import TASKS

PREFERENCE_TICKS = TASKS["wipe"].clip_ticks
"""A wipe preference clip: 2 s of 20 Hz ticks (21 frames at the server's 10 fps)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median kept)")
    parser.add_argument(
        "--clip-repeats",
        type=int,
        default=10,
        help="server clips timed for clip_cpu_ms (median kept); 0 skips it",
    )


def _cpu_ms(fn: Callable[[int], object], repeats: int) -> dict[str, float]:
    """Median and min process CPU time (all threads) of fn(i) over `repeats` calls, in ms."""
    times = []
    for i in range(repeats):
        t = time.process_time()
        fn(i)
        times.append(1e3 * (time.process_time() - t))
    return {"median": statistics.median(times), "min": min(times)}


def clip_cpu_ms(repeats: int = 10, width: int = 320, height: int = 240) -> dict[str, Any]:
    """CPU ms of what a render worker does per clip, warm (envs, GL context, encoder open):
    `PreferenceSimulator.film` of a wipe clip and of a push clip (its length varies with
    the seed: the clip runs until the cube rests) and `FeedbackSimulator.render_branch`
    of a move that slides one cell, all with the worker's renderer and π_actual (or the
    expert where no checkpoint loads)."""
    if repeats < 1:
        raise ValueError(f"repeats={repeats} must be >= 1")
    import torch

    from core.clips import FeedbackGrid, FeedbackSimulator, PreferenceSimulator, worker_renderer
    from core.policy.controller import LowLevelController
    from core.policy.learned import load_or_expert

    torch.set_num_threads(1)  # as the workers run
    controllers: dict[str, tuple[LowLevelController, str]] = {}

    def controller_for(task: str) -> LowLevelController:
        if task not in controllers:
            controllers[task] = load_or_expert(task)
        return controllers[task][0]

    with (
        tempfile.TemporaryDirectory(prefix="coachlab-clip-bench-") as tmp,
        worker_renderer(tmp, width, height) as renderer,
    ):
        pref = PreferenceSimulator(renderer, controller_for)
        pref.warm_up(("wipe", "push"))
        feedback = FeedbackSimulator(renderer, controller_for("wipe"))
        grid = FeedbackGrid(3, 3, 9)
        state = feedback.initial_state(grid, 0)
        moves = (0, 2)  # from the corner start cell these slide; 1 and 3 bump a wall
        feedback.render_branch(grid, state, moves[0])
        preference = _cpu_ms(
            lambda i: pref.film("wipe", 0.81, 0.8, i % 3, max_ticks=PREFERENCE_TICKS),
            repeats,
        )
        push = _cpu_ms(lambda i: pref.film("push", 0.5, 0.4, i % 3), repeats)
        branch = _cpu_ms(
            lambda i: feedback.render_branch(grid, state, moves[i % len(moves)]), repeats
        )
    return {
        "size": [width, height],
        "controller": controllers["wipe"][1],
        "push_controller": controllers["push"][1],
        "preference_clip_ms": preference,
        "push_clip_ms": push,
        "feedback_branch_ms": branch,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    result = benchmark_render(repeats=args.repeats)
    if args.clip_repeats > 0:
        result["clip_cpu_ms"] = clip_cpu_ms(args.clip_repeats)
    return result
