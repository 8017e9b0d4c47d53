"""A study's SI scored on fresh rollouts of each session's world: the held-out figure.

The server scores every answer on the session's own slices (its probe rollouts, the
slices Eq 2/3 are applied to), which is what the dashboard plots. docs/learning.md's
headline is the error on rollouts SI was never tuned on; this rolls each preference
session's world out again (its hidden true φ, the controller believing the middle of
Φ as the probe did, new seeds) and reads the session's first and last SI versions
there (the estimate anchored on the first version's read-out, as
`core.sysid.models.anchored_estimate`), so a study run through the API is scored as the
experiments score theirs.
For researchers after a study: it runs the rollouts in the caller's process.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, undefer

from core.sysid.models import anchored_estimate
from core.sysid.slices import HELDOUT_ROLLOUTS, heldout_seeds, rollout_slices
from core.tasks import make_env
from core.types import check_task
from server.models import ModelVersion, StudySession
from server.services.blobs import npy_load
from server.services.studies import existing_study, study_config
from server.services.sysid_updates import session_candidates, si_from_bytes
from server.statuses import ModelKind


def session_heldout(
    db: Session, session: StudySession, controller: Any, env: Any, rollouts: int
) -> dict[str, Any] | None:
    """Start and final SI error of `session` on `rollouts` fresh rollouts and on its own
    slices, with the nearest-candidate floor; None for a session with no SI version."""
    versions = db.scalars(
        select(ModelVersion)
        .options(undefer(ModelVersion.weights))
        .where(ModelVersion.session_id == session.id, ModelVersion.kind == ModelKind.SI)
        .order_by(ModelVersion.number)
    ).all()
    if not versions or session.true_phi is None or session.probe_slices is None:
        return None
    cands = session_candidates(session)
    middle = float(cands.values[len(cands) // 2])
    phi = float(session.true_phi)
    heldout = np.concatenate(
        [
            rollout_slices(env, controller, phi, middle, seed, None)
            for seed in heldout_seeds(session.seed, rollouts)
        ]
    )
    own = npy_load(session.probe_slices)
    assert versions[0].weights is not None
    first = si_from_bytes(versions[0].weights)  # what every version is anchored on
    prior = {"heldout": first.readout(heldout, cands), "own": first.readout(own, cands)}

    def errors(v: ModelVersion) -> dict[str, float]:
        assert v.weights is not None
        si = si_from_bytes(v.weights)
        held = si.readout(heldout, cands)
        return {
            "heldout": abs(anchored_estimate(prior["heldout"], held, cands) - phi),
            "heldout_mean": abs(cands.mean(held) - phi),
            "heldout_mode": abs(cands.mode(held) - phi),
            "own": abs(anchored_estimate(prior["own"], si.readout(own, cands), cands) - phi),
        }

    return {
        "session_id": session.id,
        "true_phi": phi,
        "versions": len(versions),
        "floor": float(np.abs(cands.values - phi).min()),
        "start": errors(versions[0]),
        "final": errors(versions[-1]),
    }


def study_heldout(
    db: Session, study_id: str, controller: Any, rollouts: int = HELDOUT_ROLLOUTS
) -> dict[str, Any]:
    """`session_heldout` for every (non-pooled) session of a study, and the means."""
    study = existing_study(db, study_id)
    if rollouts < 1:
        raise ValueError(f"rollouts must be at least 1, got {rollouts}")
    task = check_task(study_config(study).task)
    sessions = db.scalars(
        select(StudySession).where(StudySession.held_in(study_id)).order_by(StudySession.created_at)
    ).all()
    env = make_env(task)
    try:
        rows = [r for s in sessions if (r := session_heldout(db, s, controller, env, rollouts))]
    finally:
        env.close()
    if not rows:
        raise ValueError(f"study {study_id!r} has no session with a system-ID model yet")

    def mean(part: str, key: str) -> float:
        return float(np.mean([r[part][key] for r in rows]))

    return {
        "study": study_id,
        "task": task,
        "rollouts": rollouts,
        "sessions": rows,
        "mean": {
            part: {
                key: mean(part, key) for key in ("heldout", "heldout_mean", "heldout_mode", "own")
            }
            for part in ("start", "final")
        },
        "mean_floor": float(np.mean([r["floor"] for r in rows])),
    }
