"""`coachlab pretrain --task wipe|push [--quick] [--models-dir DIR] [--seed N]`.

Trains π_actual by imitation of P with DAgger (Alg 3), then SI (Alg 1) and the
OSI baseline on slices of π_actual's rollouts under randomised φ, and writes
DIR/<task>_policy.pt, <task>_si.pt, <task>_osi.pt and <task>_meta.json (data
sizes, seeds, metrics, code version).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.policy.controller import LowLevelController
from core.policy.evaluate import evaluate_policy
from core.policy.imitation import ImitationConfig, train_policy
from core.policy.learned import (
    REPO_ROOT,
    PolicyController,
    checkpoint_path,
    load_controller,
    models_dir,
)
from core.sysid.checkpoints import save_model
from core.sysid.models import OSI_READOUT, READOUT, OSIModel, SIModel
from core.sysid.slices import candidate_targets, collect_si_dataset, rollout_slices, slice_dim
from core.sysid.training import PretrainConfig, pretrain_osi, pretrain_si
from core.tasks import candidates_for, make_env
from core.tasks.candidates import CandidateSet
from core.types import TASK_NAMES, check_task


@dataclass(frozen=True)
class SysidDataConfig:
    """Size of the SI/OSI dataset and of the held-out check."""

    episodes: int = 200
    """Rollouts of π_actual under φ drawn from Φ, sliced with h = 3."""
    heldout_per_candidate: int = 2
    """Held-out sessions per candidate for the MAE check (controller believes the prior)."""


FULL = {
    "wipe": (ImitationConfig(expert_episodes=150, dagger_episodes=50, epochs=40), 300),
    # Push: 5 DAgger rounds of 100 learner episodes with less of P executed (0.3,
    # halving), and the end of the stroke (touching the cube in the end zone, where x_0
    # must stop) weighted ×3. 60 episodes per round left one seed of three at 0.90.
    "push": (
        ImitationConfig(
            expert_episodes=150,
            dagger_rounds=5,
            dagger_episodes=100,
            expert_mix=0.3,
            epochs=30,
            end_weight=3.0,
        ),
        200,
    ),
}
QUICK = ImitationConfig(expert_episodes=20, dagger_rounds=1, dagger_episodes=10, epochs=10)
SI_FULL = PretrainConfig(epochs=40, batch_size=256)
POLICY_HELDOUT = {"full": 100, "quick": 10}
"""Held-out resets for the π_actual check. 100, not 40: at a true rate of ~0.95 on P's
~37 successes of 40 resets, one seed's figure swings by ±0.04 (one episode is 0.027)."""
SI_QUICK = PretrainConfig(epochs=10, batch_size=256)


def code_version() -> str:
    """`git describe --always --dirty`, else the installed package version."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        try:
            return metadata.version("coachlab")
        except metadata.PackageNotFoundError:
            return "unknown"


def prior_phi(candidates: CandidateSet) -> float:
    """The middle candidate: what a session believes before SI has seen anything."""
    return float(candidates.values[len(candidates) // 2])


def sysid_heldout_errors(
    task: str,
    controller: LowLevelController,
    si: SIModel,
    osi: OSIModel,
    per_candidate: int,
    seed: int,
) -> dict[str, float | str]:
    """MAE of SI (mean and mode of its distribution), OSI, the prior (the mean of Φ) and
    the nearest-candidate floor on held-out sessions with φ drawn from Φ's continuous
    range (per_candidate · |Φ| sessions, the controller believing the prior)."""
    c = candidates_for(task)
    env = make_env(task)
    rng = np.random.default_rng(seed)
    si_err, mode_err, osi_err, prior_err, floor = [], [], [], [], []
    for _ in range(per_candidate * len(c)):
        phi = float(rng.uniform(c.values[0], c.values[-1]))
        s = rollout_slices(env, controller, phi, prior_phi(c), int(rng.integers(2**31)))
        si_err.append(abs(si.estimate(s, c) - phi))
        mode_err.append(abs(si.mode(s, c) - phi))
        osi_err.append(abs(osi.estimate(s) - phi))
        prior_err.append(abs(float(c.values.mean()) - phi))
        floor.append(nearest_candidate_error(c, phi))
    env.close()
    return {
        "si_mae": float(np.mean(si_err)),
        "si_mode_mae": float(np.mean(mode_err)),
        "osi_mae": float(np.mean(osi_err)),
        "prior_mae": float(np.mean(prior_err)),
        "si_pooling": READOUT,
        "osi_pooling": OSI_READOUT,
        "floor_mae": float(np.mean(floor)),
        "sessions": len(si_err),
    }


def nearest_candidate_error(candidates: CandidateSet, phi: float) -> float:
    """|φ - the candidate nearest φ|: the best any single candidate of Φ can do."""
    return float(np.min(np.abs(candidates.values - phi)))


def pretrain_task(
    task: str,
    out: Path,
    quick: bool = False,
    seed: int = 0,
    progress: bool = True,
    sysid_only: bool = False,
) -> dict[str, Any]:
    """Train and save π_actual, SI and OSI for `task`; returns the metadata written.

    `sysid_only` keeps the saved π_actual (and its metadata) and retrains SI and OSI.
    """
    t = check_task(task)
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    start = time.perf_counter()
    icfg, si_episodes = (QUICK, 30) if quick else FULL[t]
    icfg = ImitationConfig(**{**asdict(icfg), "seed": seed})
    path = models_dir(out) / f"{t}_meta.json"
    if sysid_only:
        controller = load_controller(t, out)
        policy_meta = json.loads(path.read_text())["policy"]
    else:
        result = train_policy(t, icfg, progress=progress)
        controller = PolicyController(t, result.net)
        controller.save(checkpoint_path(t, "policy", out))
        policy_metrics = evaluate_policy(
            t, controller, POLICY_HELDOUT["quick" if quick else "full"], seed=10_000 + seed
        )
        policy_meta = {
            "config": asdict(icfg),
            "samples": result.samples,
            "final_losses": result.losses,
            "expert_success_rate_train": result.expert_success_rate,
            "eval": policy_metrics,
            "seconds": round(time.perf_counter() - start, 1),
        }

    c = candidates_for(t)
    rng = np.random.default_rng(seed + 1)
    x, phi = collect_si_dataset(t, controller, c, si_episodes, rng)
    scfg = PretrainConfig(**{**asdict(SI_QUICK if quick else SI_FULL), "seed": seed})
    si = SIModel(slice_dim(t), len(c))
    osi = OSIModel(slice_dim(t))
    # The same slices and the same continuous φ for both: SI's target is φ's two-hot
    # over Φ, OSI's is φ itself.
    si_losses = pretrain_si(si, x, candidate_targets(c, phi), scfg)
    osi_losses = pretrain_osi(osi, x, phi, scfg)
    save_model(si, t, checkpoint_path(t, "si", out), candidates=c.values.tolist())
    save_model(osi, t, checkpoint_path(t, "osi", out))
    sysid_metrics = sysid_heldout_errors(t, controller, si, osi, 1 if quick else 2, 20_000 + seed)
    meta = {
        "task": t,
        "quick": quick,
        "seed": seed,
        "code_version": code_version(),
        "policy": policy_meta,
        "sysid": {
            "config": asdict(scfg),
            "episodes": si_episodes,
            "slices": int(x.shape[0]),
            "slice_dim": int(x.shape[1]),
            "candidates": c.values.tolist(),
            "phi_range": [float(c.values[0]), float(c.values[-1])],
            "si_final_loss": si_losses[-1],
            "osi_final_loss": osi_losses[-1],
            "heldout": sysid_metrics,
        },
        "seconds": round(time.perf_counter() - start, 1),
    }
    path.write_text(json.dumps(meta, indent=2) + "\n")
    return meta


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = sub.add_parser("pretrain", help="train π_actual, SI and OSI for a task")
    parser.add_argument("--task", choices=TASK_NAMES, required=True, help="which task")
    parser.add_argument("--quick", action="store_true", help="tiny seeded run (< 60 s)")
    parser.add_argument(
        "--models-dir", type=Path, default=None, help="output directory (default: models/)"
    )
    parser.add_argument("--seed", type=int, default=0, help="master random seed")
    parser.add_argument(
        "--sysid-only", action="store_true", help="keep the saved π_actual, retrain SI and OSI"
    )
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    out = models_dir(args.models_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = pretrain_task(
        args.task, out, quick=args.quick, seed=args.seed, sysid_only=args.sysid_only
    )
    print(
        json.dumps({"policy": meta["policy"]["eval"], "sysid": meta["sysid"]["heldout"]}, indent=2)
    )
    print(
        f"wrote {out}/{args.task}_policy.pt, _si.pt, _osi.pt and _meta.json ({meta['seconds']} s)"
    )
    return 0
