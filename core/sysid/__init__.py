"""System identification: SI over a candidate set Φ, the OSI baseline, preference losses."""

from core.sysid.losses import (
    cross_entropy_preference_loss,
    nway_preference_loss,
    soft_preference_loss,
)
from core.sysid.models import OSIModel, SIModel, mlp_trunk
from core.sysid.training import PretrainConfig, finetune_step, pretrain_osi, pretrain_si
from core.tasks.candidates import CandidateSet, cube_masses, desk_heights

__all__ = [
    "CandidateSet",
    "OSIModel",
    "PretrainConfig",
    "SIModel",
    "cross_entropy_preference_loss",
    "cube_masses",
    "desk_heights",
    "finetune_step",
    "mlp_trunk",
    "nway_preference_loss",
    "pretrain_osi",
    "pretrain_si",
    "soft_preference_loss",
]
