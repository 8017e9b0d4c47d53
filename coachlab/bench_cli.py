"""`coachlab bench NAME --out FILE`: run one benchmark and write its JSON."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from core.bench import render as bench_render
from core.bench import sim as bench_sim
from server import bench_api, bench_load


def _benchmarks() -> dict[str, ModuleType]:
    """name -> module exposing add_arguments(parser) and run(args) -> dict."""
    return {"sim": bench_sim, "render": bench_render, "load": bench_load, "api": bench_api}


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and write JSON")
    names = parser.add_subparsers(dest="benchmark", required=True)
    for name, module in _benchmarks().items():
        bench = names.add_parser(name, help=(module.__doc__ or "").splitlines()[0])
        bench.add_argument("--out", type=Path, required=True, help="JSON file to write")
        module.add_arguments(bench)
        bench.set_defaults(func=_runner(module.run))


def _runner(
    run: Callable[[argparse.Namespace], dict[str, Any]],
) -> Callable[[argparse.Namespace], int]:
    def _run(args: argparse.Namespace) -> int:
        result = run(args)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps({k: v for k, v in result.items() if not k.startswith("all_")}, indent=2))
        return 0

    return _run
