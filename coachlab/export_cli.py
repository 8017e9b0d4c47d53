"""`coachlab export --study ID --format parquet|jsonl|csv|imitation --out DIR`.

Reads the configured database directly (the server's COACHLAB_* settings), with the
same code as the export route: it runs where the data is, with no server up and no
researcher token, and cannot time out on a large study as a download can. Whoever can
read the database can read every study anyway.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from server.services.exports.files import FORMATS


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("export", help="write a study's data (docs/exports.md)")
    parser.add_argument("--study", required=True, help="study id")
    parser.add_argument("--format", choices=FORMATS, default="parquet")
    parser.add_argument("--out", type=Path, required=True, help="folder to write into")
    parser.add_argument(
        "--videos",
        action="store_true",
        help="also write every clip as MP4 under OUT/clips (state clips drawn from their "
        "poses with EGL, as the page drew them) with the state clips and their scenes",
    )
    parser.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from coachlab.store import configured_store
    from server.services.exports.files import write_export
    from server.services.studies import existing_study

    with configured_store() as (_, factory):
        with factory() as db:
            existing_study(db, args.study)
        counts: dict[str, Any] = dict(write_export(factory, args.study, args.format, args.out))
        if args.videos:
            counts["clips"] = _videos(factory, args.study, args.out)
    print(
        json.dumps(
            {"study": args.study, "format": args.format, "out": str(args.out), "rows": counts}
        )
    )
    return 0


def _videos(factory: Any, study: str, out: Path) -> dict[str, int]:
    from tqdm import tqdm

    from server.services.exports.videos import write_videos
    from server.settings import get_settings

    with tqdm(desc="clips", unit="clip", disable=None) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.n = done
            bar.refresh()

        return write_videos(factory, get_settings(), study, out, progress)
