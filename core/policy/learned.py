"""π_actual as a `LowLevelController`, and loading it from a checkpoint.

    controller = load_controller("wipe")          # models/wipe_policy.pt
    action = controller.action(env, obs, phi)     # obs from env.reset/step, φ believed

The models directory is `models/` at the repository root unless
COACHLAB_MODELS_DIR or the `models_dir` argument says otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from core.envs import TaskEnv
from core.policy.controller import ExpertController, LowLevelController
from core.policy.features import policy_features
from core.policy.network import NumpyMLP, PolicyNet
from core.types import Task, check_task

MODELS_ENV_VAR = "COACHLAB_MODELS_DIR"
REPO_ROOT = Path(__file__).resolve().parents[2]


def models_dir(override: Path | str | None = None) -> Path:
    """`override`, else $COACHLAB_MODELS_DIR, else `models/` at the repository root."""
    if override is not None:
        return Path(override)
    env = os.environ.get(MODELS_ENV_VAR)
    return Path(env) if env else REPO_ROOT / "models"


def checkpoint_path(task: str, kind: str, directory: Path | str | None = None) -> Path:
    """Where `coachlab pretrain` writes a task's 'policy', 'si' or 'osi' checkpoint."""
    if kind not in ("policy", "si", "osi"):
        raise ValueError(f"kind must be 'policy', 'si' or 'osi', got {kind!r}")
    return models_dir(directory) / f"{check_task(task)}_{kind}.pt"


def require_checkpoint(task: str, kind: str, directory: Path | str | None = None) -> Path:
    """The checkpoint's path, or FileNotFoundError saying which command writes it."""
    path = checkpoint_path(task, kind, directory)
    if not path.is_file():
        raise FileNotFoundError(
            f"no {kind} checkpoint for task {task!r} at {path}: run "
            f"`coachlab pretrain --task {task}` (or pass --models-dir / set {MODELS_ENV_VAR})"
        )
    return path


class PolicyController:
    """π_actual(a | s, g, φ): the trained MLP; the goal/target is part of the observation."""

    def __init__(self, task: str, net: PolicyNet) -> None:
        self.task: Task = check_task(task)
        self.net = net.eval()
        self._forward = NumpyMLP(net)

    def action(self, env: TaskEnv, obs: NDArray[np.float64], phi: float) -> NDArray[np.float32]:
        """The normalised x_0 velocity (3,) in [-1, 1] for `obs`, believing φ = phi."""
        x = policy_features(self.task, obs, float(phi))
        return np.clip(self._forward(x), -1.0, 1.0).astype(np.float32)

    def save(self, path: Path) -> None:
        atomic_torch_save({"task": self.task, **self.net.to_checkpoint()}, path)


def atomic_torch_save(obj: Any, path: Path) -> None:
    """torch.save into a hidden file beside `path`, then rename it into place: a reader
    (a worker starting while `coachlab serve` pretrains beside it) sees the old file or
    the whole new one, never half of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_or_expert(task: str, models_dir: Path | None = None) -> tuple[LowLevelController, str]:
    """π_actual if its checkpoint loads, else the expert P; returns (controller, label)."""
    try:
        return load_controller(task, models_dir), "pi_actual"
    except (FileNotFoundError, ValueError) as err:
        return ExpertController(), f"expert (pi_actual unavailable: {type(err).__name__})"


def load_controller(task: str, models_dir: Path | None = None) -> PolicyController:
    """The pretrained π_actual for `task`; FileNotFoundError if `coachlab pretrain` has not run."""
    path = require_checkpoint(task, "policy", models_dir)
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if ckpt.get("task") != task:
        raise ValueError(f"{path} holds a policy for task {ckpt.get('task')!r}, not {task!r}")
    return PolicyController(task, PolicyNet.from_checkpoint(ckpt))
