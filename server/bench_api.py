"""Answer-to-next-query wait (p50/p95) for feedback steps and 2-way preferences, and capacity."""

from __future__ import annotations

import argparse
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=20, help="queries per simulated session")
    parser.add_argument("--max-participants", type=int, default=32)


def run(args: argparse.Namespace) -> dict[str, Any]:
    from server.bench_run import run_bench

    return run_bench(steps=args.steps, max_participants=args.max_participants)
