"""Shared by fig4b and fig5: the models a preference experiment runs on, and output writers.

Full runs load the checkpoints of `coachlab pretrain` (π_actual as the clip
controller, SI, OSI). Quick runs never read `models/`: they train a small SI and
OSI on the fly from the expert P's rollouts and use P as the clip controller
(π_actual imitates P; its fidelity is measured separately), so tests are hermetic.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.envs import TaskEnv
from core.policy.controller import ExpertController, LowLevelController
from core.policy.learned import load_controller
from core.pretrain_cli import prior_phi
from core.sysid.checkpoints import load_osi, load_si
from core.sysid.models import READOUT, OSIModel, Pooling, SIModel, anchored_estimate
from core.sysid.slices import (
    HELDOUT_ROLLOUTS,
    PROBE_ROLLOUTS,
    candidate_targets,
    collect_si_dataset,
    rollout_slices,
    slice_dim,
)
from core.sysid.training import PretrainConfig, pretrain_osi, pretrain_si
from core.tasks import candidates_for
from core.tasks.candidates import CandidateSet
from core.types import FloatArray, Task, check_task


@dataclass
class SysidModels:
    """What a preference experiment needs for one task."""

    task: str
    candidates: CandidateSet
    controller: LowLevelController
    si: SIModel
    osi: OSIModel
    source: str


QUICK_EPISODES: dict[Task, int] = {"wipe": 60, "push": 40}
"""Rollouts of the quick mode's tiny SI/OSI training set, per task."""


def experiment_models(
    task: str, quick: bool, seed: int, models_dir: Path | None = None
) -> SysidModels:
    """Checkpoints (full) or tiny on-the-fly models (quick) for `task`."""
    t = check_task(task)
    torch.set_num_threads(1)
    c = candidates_for(t)
    if not quick:
        return SysidModels(
            t,
            c,
            load_controller(t, models_dir),
            load_si(t, models_dir),
            load_osi(t, models_dir),
            "checkpoints",
        )
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x, phi = collect_si_dataset(t, ExpertController(), c, QUICK_EPISODES[t], rng, stride=3)
    cfg = PretrainConfig(epochs=15, batch_size=256, seed=seed)
    si, osi = SIModel(slice_dim(t), len(c)), OSIModel(slice_dim(t))
    pretrain_si(si, x, candidate_targets(c, phi), cfg)
    pretrain_osi(osi, x, phi, cfg)
    return SysidModels(t, c, ExpertController(), si, osi, "quick: trained on the fly, expert clips")


def draw_truths(candidates: CandidateSet, n: int, rng: np.random.Generator) -> list[float]:
    """n true φ drawn uniformly from the continuous range Φ covers (not from Φ itself)."""
    lo, hi = float(candidates.values[0]), float(candidates.values[-1])
    return [float(v) for v in rng.uniform(lo, hi, n)]


@dataclass
class SessionWorld:
    """One session's world: true φ, SI's own slices and held-out slices (other seeds)."""

    phi: float
    slices: FloatArray
    heldout: FloatArray
    session_seed: int
    rollout_seeds: list[int]
    prior_own: np.ndarray
    """The pretrained SI's read-out of the own slices (what `anchored_estimate` anchors on)."""
    prior_heldout: np.ndarray
    """The same on the held-out rollouts."""


def make_world(
    env: TaskEnv, models: SysidModels, phi: float, rng: np.random.Generator
) -> SessionWorld:
    """Roll out the controller believing the prior in the world φ: `PROBE_ROLLOUTS` times
    for the session's own slices (the probe, as a study session's), `HELDOUT_ROLLOUTS`
    times more (fresh seeds) for held-out scoring."""
    prior = prior_phi(models.candidates)
    seeds = [int(rng.integers(2**31)) for _ in range(PROBE_ROLLOUTS + HELDOUT_ROLLOUTS)]
    runs = [rollout_slices(env, models.controller, phi, prior, s) for s in seeds]
    own = np.concatenate(runs[:PROBE_ROLLOUTS])
    held = np.concatenate(runs[PROBE_ROLLOUTS:])
    c, si = models.candidates, models.si
    return SessionWorld(
        phi,
        own,
        held,
        int(rng.integers(2**31)),
        seeds,
        si.readout(own, c),
        si.readout(held, c),
    )


@dataclass
class Scores:
    """Absolute errors of one SI state in one world."""

    own: float
    """The estimate (`anchored_estimate`), on the session's own slices."""
    heldout: float
    """The estimate on held-out rollouts of the same world (the headline)."""
    heldout_mean: float
    """The distribution's mean, on the held-out rollouts."""
    heldout_mode: float
    """The distribution's mode, on the held-out rollouts."""


def score(si: SIModel, c: CandidateSet, world: SessionWorld, pooling: Pooling = READOUT) -> Scores:
    """`pooling`: how one belief is read from the slices (`core.sysid.models.Pooling`)."""
    held = si.readout(world.heldout, c, pooling)  # one pass for the estimate, mean and mode
    own = si.readout(world.slices, c, pooling)
    return Scores(
        abs(anchored_estimate(world.prior_own, own, c) - world.phi),
        abs(anchored_estimate(world.prior_heldout, held, c) - world.phi),
        abs(c.mean(held) - world.phi),
        abs(c.mode(held) - world.phi),
    )


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
