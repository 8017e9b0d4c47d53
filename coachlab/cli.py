"""The `coachlab` command line: one subcommand per job, each in its own module."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from coachlab import bench_cli, export_cli, heldout_cli
from core import pretrain_cli
from core.experiments import cli as experiments_cli
from server import cli as server_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coachlab", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    experiments_cli.register(sub)
    bench_cli.register(sub)
    export_cli.register(sub)
    heldout_cli.register(sub)
    pretrain_cli.register(sub)
    server_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result: int = args.func(args)
    except ValueError as exc:
        print(f"coachlab: error: {exc}", file=sys.stderr)
        return 2
    return result


if __name__ == "__main__":
    raise SystemExit(main())
