"""Render benchmark: frames/s, 3 s clip time (sim + render + H.264) at 320x240 and 640x480."""

from __future__ import annotations

import argparse
from typing import Any

from core.render import benchmark_render


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median kept)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    return benchmark_render(repeats=args.repeats)
