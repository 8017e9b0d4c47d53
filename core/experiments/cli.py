"""`coachlab experiment FIG --out DIR [--quick] [--seed N]`: one command per paper figure.

Each figure lives in its own module exposing `run(out: Path, quick: bool, seed: int)
-> dict` that writes DIR/<fig>.csv, DIR/<fig>.png (or several PNGs) and
DIR/summary.json, and returns the summary.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path
from typing import Any

FIGURES: dict[str, str] = {
    "fig4a": "core.experiments.fig4a",
    "fig4b": "core.experiments.fig4b",
    "fig5": "core.experiments.fig5",
    "fig6": "core.experiments.fig6",
    "teacher-bias": "core.experiments.teacher_bias",
    "efficiency": "core.experiments.efficiency",
    "legibility": "core.experiments.legibility",
}


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("experiment", help="reproduce one of the paper's figures")
    parser.add_argument("figure", choices=sorted(FIGURES), help="which figure")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--quick", action="store_true", help="small seeded run (seconds), for tests"
    )
    parser.add_argument("--seed", type=int, default=0, help="master random seed")
    parser.add_argument(
        "--teacher",
        default=None,
        help="fig4b: a preference teacher spec (default 'perfect'; 'pixel[:EPS]' films each "
        "query and judges the clips' bytes); fig5: the teacher "
        "family, 'perfect' (the closest candidate, wrong level w), 'visible' (judges "
        "the clips, mistake rate w) or 'pixel' (judges the filmed clips' MP4 bytes alone, "
        "mistake rate w)",
    )
    parser.add_argument(
        "--frames",
        choices=("egl", "browser"),
        default=None,
        help="legibility: whose pixels the pixel teacher reads, 'egl' (the server's EGL "
        "clips, the default) or 'browser' (the clips as the page's three.js renderer draws "
        "them, in headless Chromium; needs Playwright and Chromium)",
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    extra: dict[str, Any] = {} if args.teacher is None else {"teacher": args.teacher}
    if args.frames is not None:
        if args.figure != "legibility":
            raise SystemExit("--frames: only the legibility experiment reads frames")
        extra["frames"] = args.frames
    module = importlib.import_module(FIGURES[args.figure])
    args.out.mkdir(parents=True, exist_ok=True)
    from core.experiments.browser_films import BrowserUnavailable

    try:
        summary: dict[str, Any] = module.run(args.out, quick=args.quick, seed=args.seed, **extra)
    except BrowserUnavailable as err:  # no Playwright, Chromium or three.js: say which
        raise SystemExit(f"coachlab: error: {err}") from None
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}/summary.json and figures")
    return 0
