"""Saving and loading SI/OSI checkpoints written by `coachlab pretrain`.

si = load_si("wipe")                     # models/wipe_si.pt -> SIModel (eval mode)
phi_hat = si.estimate(slices, candidates_for("wipe"))
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from core.policy.learned import atomic_torch_save, require_checkpoint
from core.sysid.models import OSIModel, SIModel
from core.types import check_task


def save_model(model: SIModel | OSIModel, task: str, path: Path, **extra: Any) -> None:
    """torch.save the model's checkpoint dict with its task and any extra metadata."""
    atomic_torch_save({"task": check_task(task), **model.to_checkpoint(), **extra}, path)


def _load(task: str, kind: str, models_dir: Path | None) -> dict[str, Any]:
    path = require_checkpoint(task, kind, models_dir)
    ckpt: dict[str, Any] = torch.load(path, map_location="cpu", weights_only=False)
    if ckpt.get("task") != task:
        raise ValueError(f"{path} holds a model for task {ckpt.get('task')!r}, not {task!r}")
    return ckpt


def load_si(task: str, models_dir: Path | None = None) -> SIModel:
    """The pretrained SI model of `task`; FileNotFoundError if `coachlab pretrain` has not run."""
    return SIModel.from_checkpoint(_load(task, "si", models_dir)).eval()


def load_osi(task: str, models_dir: Path | None = None) -> OSIModel:
    """The pretrained OSI baseline of `task`."""
    return OSIModel.from_checkpoint(_load(task, "osi", models_dir)).eval()
