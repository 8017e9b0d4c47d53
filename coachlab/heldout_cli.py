"""`coachlab heldout --study ID [--rollouts N] [--out FILE]`: a preference study's SI
scored on fresh rollouts of each session's world (`server.services.heldout`).

Reads the configured database directly, as `coachlab export` does, and runs the
rollouts here with the controller the server serves (`models/`' π_actual, else the
expert P); a session filmed with another controller is refused rather than scored on
worlds it never saw.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from core.sysid.slices import HELDOUT_ROLLOUTS


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser(
        "heldout", help="a study's system-ID error on fresh rollouts (docs/learning.md)"
    )
    parser.add_argument("--study", required=True, help="study id")
    parser.add_argument("--rollouts", type=int, default=HELDOUT_ROLLOUTS)
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    parser.set_defaults(func=_heldout)


def _heldout(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from coachlab.store import configured_store
    from core.policy.learned import load_or_expert
    from server.models import StudySession
    from server.services.heldout import study_heldout
    from server.services.studies import existing_study, study_config
    from server.statuses import CONTROLLER_PENDING

    with configured_store() as (settings, factory), factory() as db:
        task = study_config(existing_study(db, args.study)).task
        controller, label = load_or_expert(task, settings.models_dir)
        filmed = set(
            db.scalars(select(StudySession.controller).where(StudySession.held_in(args.study)))
        )
        other = filmed - {label, CONTROLLER_PENDING}
        if other:
            raise ValueError(
                f"sessions of {args.study!r} ran {sorted(other)}, this machine serves "
                f"{label!r}: point COACHLAB_MODELS_DIR at the checkpoints they used"
            )
        report = study_heldout(db, args.study, controller, args.rollouts)
    report["controller"] = label
    text = json.dumps(report, indent=2)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    print(text)
    return 0
