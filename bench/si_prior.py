"""Where a session's system identification starts: the pretrained read of its probe
slices against the prior (`si_start='prior'`, the demo studies'), each then fine-tuned by
a perfect teacher's answers (Alg 2, the server's defaults: belief sampling, lr 0.1,
gradient bound 1.0), on Fig 5's worlds (truths from Φ's range, seed 0).

    python -m bench.si_prior [--sessions 6] [--answers 20]

Prints the mean error of the estimate on each session's own slices (what the dashboard
shows) every 5 answers, per task and start. Needs the pretrained checkpoints.
"""

from __future__ import annotations

import argparse
import copy

import numpy as np

from core.experiments.fig5 import prepare_worlds
from core.humans.preference import ClosestCandidateTeacher
from core.sysid.config import FinetuneConfig
from core.sysid.finetune import PreferenceSession
from core.tasks import TASKS
from server.schemas import StudyConfig
from server.services.si_start import start_model


def errors(task: str, start: str, sessions: int, answers: int) -> np.ndarray:
    """(sessions, answers + 1) errors of the estimate on each session's own slices."""
    w = prepare_worlds(task, False, 0, sessions)
    cfg = StudyConfig.model_validate({"task": task, "si_start": start})
    out = np.zeros((sessions, answers + 1))
    for j, world in enumerate(w.worlds):
        model = copy.deepcopy(w.models.si)
        start_model(model, "pretrained", cfg)
        session = PreferenceSession(
            model,
            w.models.candidates,
            w.env,
            w.models.controller,
            world.phi,
            world.slices,
            FinetuneConfig(sampling=cfg.sampling),
        )
        rng = np.random.default_rng(world.session_seed)
        for k in range(answers + 1):
            if k:
                session.step(ClosestCandidateTeacher(), rng)
            out[j, k] = abs(session.estimate() - world.phi)
    w.env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=6)
    ap.add_argument("--answers", type=int, default=20)
    args = ap.parse_args()
    for task in TASKS:
        for start in ("pretrained", "prior"):
            mean = errors(task, start, args.sessions, args.answers).mean(axis=0)
            curve = " ".join(f"{k}:{mean[k]:.4f}" for k in range(0, args.answers + 1, 5))
            print(f"{task} {start}: {curve}", flush=True)


if __name__ == "__main__":
    main()
