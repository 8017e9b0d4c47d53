"""How SI's belief is read from a session's many slices: the average of the per-slice
distributions (`pooling="mean"`, what the figures reported until this bench) against
their normalised geometric mean (`"log_linear"`, the read-out since, `READOUT`),
scored on held-out rollouts of Fig 5's worlds (truths from Φ's range) while Alg 2
runs unchanged (Eq 2 over the shown candidates; the update and the query rule work on
the mean pool; only the read-out differs).

    python -m bench.sysid_pooling [--task push] [--seed 1] [--sessions 20] [--answers 30]
        [--sampling infogain] [--wrong 0.0]

Prints, per pooling, the mean held-out |error| of the estimate (anchored on the
pretrained read-out, `core.sysid.models.anchored_estimate`, with the pooling's belief)
after 0, 5, 10, 20 and the last answer,
the floor, and the first answer count within 1 mm / 0.03 kg of it (the efficiency
experiment's `answers_to_floor`). Needs the pretrained checkpoints.
"""

from __future__ import annotations

import argparse
from typing import get_args

import numpy as np

from core.experiments.efficiency_sysid import TOLERANCE, first_within
from core.experiments.fig5 import prepare_worlds, run_sessions
from core.humans.preference import ClosestCandidateTeacher
from core.sysid.config import FinetuneConfig, Sampling
from core.sysid.models import Pooling


def heldout_errors(
    task: str, seed: int, sessions: int, answers: int, sampling: Sampling, wrong: float
) -> tuple[dict[Pooling, np.ndarray], float]:
    """{pooling: (sessions, answers + 1) held-out errors} and the mean floor. Each pooling
    replays the same sessions (same seeds, same answers): only the read-out differs."""
    w = prepare_worlds(task, False, seed, sessions)
    cfg = FinetuneConfig(sampling=sampling)
    teacher = ClosestCandidateTeacher(wrong)
    errs = {p: run_sessions(w, teacher, answers, cfg, p)["heldout"] for p in get_args(Pooling)}
    w.env.close()
    return errs, float(w.setup["floor"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="push", choices=("wipe", "push"))
    ap.add_argument("--seed", type=int, default=1, help="1 tuned the query rule; 0 evaluates")
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--answers", type=int, default=30)
    ap.add_argument("--sampling", default="infogain", choices=get_args(Sampling))
    ap.add_argument("--wrong", type=float, default=0.0, help="the faked human's wrong rate")
    a = ap.parse_args()
    errs, floor = heldout_errors(a.task, a.seed, a.sessions, a.answers, a.sampling, a.wrong)
    marks = sorted({0, 5, 10, 20, a.answers} & set(range(a.answers + 1)))
    print(f"{a.task} seed {a.seed}, {a.sessions} sessions, {a.sampling}, wrong {a.wrong}")
    print(f"floor {floor:.4f}; held-out mean |error| after {marks} answers")
    for p, e in errs.items():
        mean = e.mean(axis=0).tolist()
        reach = first_within(mean, floor, TOLERANCE[a.task])
        row = " ".join(f"{mean[k]:.4f}" for k in marks)
        print(f"  {p:10s} {row}   answers_to_floor {reach}")


if __name__ == "__main__":
    main()
