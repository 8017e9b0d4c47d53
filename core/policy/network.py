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
from numpy.typing import NDArray
from torch import nn

FloatArray = NDArray[np.float64]
ACTION_DIM = 3
_STD_FLOOR = 1e-6


class PolicyNet(nn.Module):
    """ReLU MLP features -> normalised action (3,), inputs standardised by stored moments."""

    x_mean: torch.Tensor
    x_std: torch.Tensor

    def __init__(self, input_dim: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        if input_dim < 1 or not hidden or any(h < 1 for h in hidden):
            raise ValueError(f"need input_dim >= 1 and positive widths, got {input_dim}, {hidden}")
        self.input_dim = int(input_dim)
        self.hidden = tuple(int(h) for h in hidden)
        layers: list[nn.Module] = []
        width = self.input_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, ACTION_DIM))
        self.net = nn.Sequential(*layers)
        self.register_buffer("x_mean", torch.zeros(self.input_dim))
        self.register_buffer("x_std", torch.ones(self.input_dim))

    def fit_normaliser(self, x: torch.Tensor) -> None:
        """Set the input moments from training features (N, input_dim)."""
        self._check(x)
        std = x.std(dim=0, unbiased=False)
        self.x_mean.copy_(x.mean(dim=0))
        self.x_std.copy_(torch.where(std < _STD_FLOOR, torch.ones_like(std), std))

    def _check(self, x: torch.Tensor) -> None:
        if x.dim() != 2 or x.shape[1] != self.input_dim:
            raise ValueError(f"features must be (B, {self.input_dim}), got {tuple(x.shape)}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Predicted normalised actions (B, 3), unclipped."""
        self._check(x)
        out: torch.Tensor = self.net((x - self.x_mean) / self.x_std)
        return out

    def to_checkpoint(self) -> dict[str, Any]:
        return {
            "kind": "policy",
            "config": {"input_dim": self.input_dim, "hidden": list(self.hidden)},
            "state_dict": self.state_dict(),
        }

    @classmethod
    def from_checkpoint(cls, ckpt: dict[str, Any]) -> PolicyNet:
        if ckpt.get("kind") != "policy":
            raise ValueError(f"checkpoint is of kind {ckpt.get('kind')!r}, expected 'policy'")
        cfg = ckpt["config"]
        net = cls(cfg["input_dim"], cfg["hidden"])
        net.load_state_dict(ckpt["state_dict"])
        net.eval()
        return net


class NumpyMLP:
    """A frozen numpy copy of a PolicyNet for fast single-sample inference."""

    def __init__(self, net: PolicyNet) -> None:
        self.mean = net.x_mean.detach().double().numpy().copy()
        self.std = net.x_std.detach().double().numpy().copy()
        linears = [m for m in net.net if isinstance(m, nn.Linear)]
        self.weights = [m.weight.detach().double().numpy().T.copy() for m in linears]
        self.biases = [m.bias.detach().double().numpy().copy() for m in linears]
        self.input_dim = net.input_dim

    def __call__(self, x: FloatArray) -> FloatArray:
        if x.shape != (self.input_dim,):
            raise ValueError(f"features must be ({self.input_dim},), got {x.shape}")
        h = (x - self.mean) / self.std
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return h
