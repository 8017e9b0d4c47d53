"""A CoachLab export as imitation's `PreferenceDataset` (imitation 1.0.1).

Standalone on purpose: imitation 1.0.1 pins gymnasium ~0.29, which CoachLab's own
environment cannot share, so this file runs where imitation is installed and needs only
imitation, numpy and pyarrow. It reads what `coachlab export --format imitation` writes
(docs/exports.md):

- clips.parquet: each preference clip's trajectory fragment, `observations` (T, S: the
  task's slice state per 20 Hz tick) and `actions` (T, 3);
- preference_pairs.parquet: (clip1_id, clip2_id, preference), the probability that
  clip 1 is preferred (1.0 chosen, 0.5 tie).

A fragment becomes a `Trajectory` of T observations and the T - 1 actions between them
(no rewards: people gave preferences, not rewards).

    python imitation_adapter.py EXPORT_DIR [--train]

prints the dataset's size and, with --train, one step of imitation's reward-model
training on it (BasicRewardNet, PreferenceModel, cross-entropy loss), as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import torch
from gymnasium import spaces
from imitation.algorithms.preference_comparisons import (
    BasicRewardTrainer,
    CrossEntropyRewardLoss,
    PreferenceDataset,
    PreferenceModel,
)
from imitation.data.types import Trajectory
from imitation.rewards.reward_nets import BasicRewardNet


def load_fragments(export_dir: Path) -> dict[str, Trajectory]:
    """clip id -> its fragment, for every clip that has one (two ticks at least)."""
    table = pq.read_table(export_dir / "clips.parquet", columns=["id", "observations", "actions"])
    out = {}
    for row in table.to_pylist():
        if row["observations"] is None or len(row["observations"]) < 2:
            continue
        obs = np.asarray(row["observations"], dtype=np.float32)
        acts = np.asarray(row["actions"], dtype=np.float32)
        out[row["id"]] = Trajectory(obs=obs, acts=acts[:-1], infos=None, terminal=False)
    return out


def preference_dataset(export_dir: Path) -> tuple[PreferenceDataset, dict[str, Any]]:
    """The export's pairwise preferences as a PreferenceDataset, and what was skipped."""
    fragments = load_fragments(Path(export_dir))
    pairs = pq.read_table(Path(export_dir) / "preference_pairs.parquet").to_pylist()
    kept = [p for p in pairs if p["clip1_id"] in fragments and p["clip2_id"] in fragments]
    dataset = PreferenceDataset()
    if kept:
        dataset.push(
            [(fragments[p["clip1_id"]], fragments[p["clip2_id"]]) for p in kept],
            np.array([p["preference"] for p in kept], dtype=np.float32),
        )
    return dataset, {"pairs": len(kept), "skipped": len(pairs) - len(kept)}


def reward_net_for(dataset: PreferenceDataset) -> BasicRewardNet:
    """A reward net over the fragments' observation and action sizes."""
    first = dataset.fragments1[0]
    obs = spaces.Box(low=-np.inf, high=np.inf, shape=first.obs.shape[1:], dtype=np.float32)
    acts = spaces.Box(low=-np.inf, high=np.inf, shape=first.acts.shape[1:], dtype=np.float32)
    return BasicRewardNet(obs, acts)


def train_one_step(dataset: PreferenceDataset, seed: int = 0) -> dict[str, Any]:
    """One optimiser step of imitation's reward-model training over the whole dataset
    (one batch, one epoch); the loss on the dataset before and after."""
    torch.manual_seed(seed)
    model = PreferenceModel(reward_net_for(dataset))
    loss = CrossEntropyRewardLoss()
    trainer = BasicRewardTrainer(
        model, loss, rng=np.random.default_rng(seed), batch_size=len(dataset), epochs=1
    )
    pairs = list(zip(dataset.fragments1, dataset.fragments2, strict=True))
    before_params = [p.detach().clone() for p in model.parameters()]
    with torch.no_grad():
        before = loss(pairs, dataset.preferences, model).loss.item()
    trainer.train(dataset)
    with torch.no_grad():
        after = loss(pairs, dataset.preferences, model).loss.item()
    changed = any(
        not torch.equal(a, b) for a, b in zip(before_params, model.parameters(), strict=True)
    )
    return {"loss_before": before, "loss_after": after, "params_changed": changed}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("export_dir", type=Path)
    parser.add_argument("--train", action="store_true", help="train the reward model one step")
    args = parser.parse_args()
    dataset, counts = preference_dataset(args.export_dir)
    report: dict[str, Any] = {**counts, "dataset_len": len(dataset)}
    if len(dataset):
        first = dataset[0]
        report["obs_shape"] = list(first[0][0].obs.shape)
        report["acts_shape"] = list(first[0][0].acts.shape)
    if args.train and len(dataset):
        report.update(train_one_step(dataset))
    print(json.dumps(report))


if __name__ == "__main__":
    main()
