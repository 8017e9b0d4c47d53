"""Answer-to-next-query wait (p50/p95) for feedback steps and 2-way preferences, and capacity."""

from __future__ import annotations

import argparse
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=20, help="queries per timed session")
    parser.add_argument("--max-participants", type=int, default=32)
    parser.add_argument(
        "--level-budget", type=int, default=8, help="queries per session at each concurrency"
    )
    parser.add_argument(
        "--decide-s",
        type=float,
        default=0.5,
        help="seconds a participant takes after watching a clip through, before answering",
    )
    parser.add_argument(
        "--render-workers", type=int, default=2, help="`coachlab serve --render-workers N`"
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    from bench.run import run_bench

    return run_bench(
        steps=args.steps,
        max_participants=args.max_participants,
        level_budget=args.level_budget,
        decide_s=args.decide_s,
        render_workers=args.render_workers,
    )
