"""`coachlab bench NAME --out FILE`: run one benchmark and write its JSON."""

from __future__ import annotations

import argparse
import importlib
import json
from collections.abc import Callable
from pathlib import Path

# name -> module exposing add_arguments(parser) and run(args) -> dict
BENCHMARKS: dict[str, str] = {
    "sim": "core.bench.sim",
    "render": "core.bench.render",
    "load": "server.bench_load",
    "api": "server.bench_api",
}


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and write JSON")
    names = parser.add_subparsers(dest="benchmark", required=True)
    for name, module_name in BENCHMARKS.items():
        module = importlib.import_module(module_name)
        bench = names.add_parser(name, help=(module.__doc__ or "").splitlines()[0])
        bench.add_argument("--out", type=Path, required=True, help="JSON file to write")
        module.add_arguments(bench)
        bench.set_defaults(func=_runner(module_name))


def _runner(module_name: str) -> Callable[[argparse.Namespace], int]:
    def _run(args: argparse.Namespace) -> int:
        result = importlib.import_module(module_name).run(args)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps({k: v for k, v in result.items() if not k.startswith("all_")}, indent=2))
        return 0

    return _run
