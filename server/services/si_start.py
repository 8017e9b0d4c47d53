"""Where a session's system identification starts: the pretrained read of its probe
slices (near the truth already) or the prior, which leaves the preferences room to help."""

from __future__ import annotations

import torch

from core.sysid.models import SIModel
from server.schemas import StudyConfig


def start_model(model: SIModel, origin: str, cfg: StudyConfig) -> str:
    """Apply the study's `si_start` to `model` (the initial SI, in place); its origin label.

    'prior' zeroes SI's output layer: every slice then reads the uniform belief over Φ
    (the estimate is Φ's mean), while the trunk keeps what pretraining learned, so Eq 2
    moves the belief from the first answer on (the head's gradient is the trunk's
    features). Measured with the pretrained trunk, a perfect teacher and belief sampling
    (6 sessions a task, seed 0): desk height 27 -> 5 mm in 20 answers, cube mass
    0.25 -> 0.08 kg; from the pretrained read, 6 -> 1 mm and 0.11 -> 0.02 kg
    (`python -m bench.si_prior`)."""
    if cfg.si_start != "prior":
        return origin
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.zero_()
    return f"prior (uniform over Φ; trunk {origin})"
