"""π_actual's network: an MLP over (observation, φ) features with its own normaliser.

Torch for training; a numpy copy of the weights for the per-tick forward pass,
which is what a 20 Hz controller inside a simulation loop needs (a torch call
costs tens of microseconds of overhead per tick, the numpy forward a few).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from core.types import FloatArray

ACTION_DIM = 3
_STD_FLOOR = 1e-6


class PolicyNet(nn.Module):
    """ReLU MLP features -> normalised action (3,), inputs standardised by stored moments.

    With `members` > 1 it is an ensemble of independently initialised MLPs of the same
    shape, each regressed on P's actions on its own (the losses add up, so they do not
    interact), whose outputs are averaged: imitation from one initialisation varies by
    a few episodes in where x_0 stops at the end of a push; the mean of several is steadier.
    """

    x_mean: torch.Tensor
    x_std: torch.Tensor

    def __init__(
        self, input_dim: int, hidden: Sequence[int] = (256, 256), members: int = 1
    ) -> None:
        super().__init__()
        if input_dim < 1 or not hidden or any(h < 1 for h in hidden) or members < 1:
            raise ValueError(
                "need input_dim >= 1, positive widths and members >= 1, got "
                f"{input_dim}, {hidden}, {members}"
            )
        self.input_dim = int(input_dim)
        self.hidden = tuple(int(h) for h in hidden)
        self.members = int(members)
        # Member 0 is `net` (the single-network checkpoint layout), the rest `others`.
        self.net = self._mlp()
        self.others = nn.ModuleList(self._mlp() for _ in range(self.members - 1))
        self.register_buffer("x_mean", torch.zeros(self.input_dim))
        self.register_buffer("x_std", torch.ones(self.input_dim))

    def _mlp(self) -> nn.Sequential:
        layers: list[nn.Module] = []
        width = self.input_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, ACTION_DIM))
        return nn.Sequential(*layers)

    def member_nets(self) -> list[nn.Sequential]:
        return [self.net, *(m for m in self.others if isinstance(m, nn.Sequential))]

    def fit_normaliser(self, x: torch.Tensor) -> None:
        """Set the input moments from training features (N, input_dim)."""
        self._check(x)
        std = x.std(dim=0, unbiased=False)
        self.x_mean.copy_(x.mean(dim=0))
        self.x_std.copy_(torch.where(std < _STD_FLOOR, torch.ones_like(std), std))

    def _check(self, x: torch.Tensor) -> None:
        if x.dim() != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"features must be (B, {self.input_dim}), got {tuple(x.shape)}")

    def member_outputs(self, x: torch.Tensor) -> torch.Tensor:
        """Each member's predicted normalised actions, (members, B, 3), unclipped."""
        self._check(x)
        z = (x - self.x_mean) / self.x_std
        return torch.stack([m(z) for m in self.member_nets()])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted normalised actions (B, 3), unclipped: the members' mean."""
        return self.member_outputs(x).mean(dim=0)

    def to_checkpoint(self) -> dict[str, Any]:
        return {
            "kind": "policy",
            "config": {
                "input_dim": self.input_dim,
                "hidden": list(self.hidden),
                "members": self.members,
            },
            "state_dict": self.state_dict(),
        }

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> PolicyNet:
        if ckpt.get("kind") != "policy":
            raise ValueError(f"checkpoint is of kind {ckpt.get('kind')!r}, expected 'policy'")
        cfg = ckpt["config"]
        net = cls(cfg["input_dim"], cfg["hidden"], cfg.get("members", 1))
        net.load_state_dict(ckpt["state_dict"])
        net.eval()
        return net


class NumpyMLP:
    """A frozen numpy copy of a PolicyNet for fast single-sample inference."""

    def __init__(self, net: PolicyNet) -> None:
        self.mean = net.x_mean.detach().double().numpy().copy()
        self.std = net.x_std.detach().double().numpy().copy()
        self.members: list[tuple[list[FloatArray], list[FloatArray]]] = []
        for member in net.member_nets():
            linears = [m for m in member if isinstance(m, nn.Linear)]
            self.members.append(
                (
                    [m.weight.detach().double().numpy().T.copy() for m in linears],
                    [m.bias.detach().double().numpy().copy() for m in linears],
                )
            )
        self.input_dim = net.input_dim

    def __call__(self, x: FloatArray) -> FloatArray:
        if x.shape != (self.input_dim,):
            raise ValueError(f"features must be ({self.input_dim},), got {x.shape}")
        z = (x - self.mean) / self.std
        total = np.zeros(ACTION_DIM)
        for weights, biases in self.members:
            h = z
            last = len(weights) - 1
            for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
                h = h @ w + b
                if i < last:
                    np.maximum(h, 0.0, out=h)
            total += h
        return total / len(self.members)
