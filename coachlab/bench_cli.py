"""`coachlab bench NAME --out FILE`: run one benchmark and write its JSON.

The benchmarks live in the repository's `bench/` folder, next to `core/`, not in the
installed packages: `coachlab bench` runs from a source checkout (an editable install)
and puts the checkout's root on sys.path before it imports them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import core

NO_CHECKOUT = "coachlab bench runs from a source checkout: bench/ not found next to core/"


def checkout_root() -> Path | None:
    """The source checkout `core` was imported from, if it has a `bench/` folder."""
    root = Path(core.__file__).resolve().parents[1]
    return root if (root / "bench" / "__init__.py").is_file() else None


def _benchmarks(root: Path) -> dict[str, ModuleType]:
    """name -> module exposing add_arguments(parser) and run(args) -> dict."""
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from bench import api, flood, load, page, render, sim

    return {
        "sim": sim,
        "render": render,
        "load": load,
        "api": api,
        "flood": flood,
        "page": page,
    }


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and write JSON")
    root = checkout_root()
    if root is None:
        parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        parser.set_defaults(func=_no_checkout)
        return
    names = parser.add_subparsers(dest="benchmark", required=True)
    for name, module in _benchmarks(root).items():
        bench = names.add_parser(name, help=(module.__doc__ or "").splitlines()[0])
        bench.add_argument("--out", type=Path, required=True, help="JSON file to write")
        module.add_arguments(bench)
        bench.set_defaults(func=_runner(module.run))


def _no_checkout(args: argparse.Namespace) -> int:
    print(NO_CHECKOUT, file=sys.stderr)
    return 2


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
