"""π_abstract: a tabular softmax over per-state action preferences θ."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.planner.grid import Move
from core.types import FloatArray


def softmax_probs(theta: FloatArray, s: int, temperature: float) -> FloatArray:
    """π(·|s) = softmax(θ[s] / temperature), shifted by the max for stability."""
    z = theta[s] / temperature
    e = np.exp(z - z.max())
    return e / e.sum()


def grad_log_softmax(theta: FloatArray, s: int, a: int, temperature: float) -> FloatArray:
    """∇_θ log π(a|s): row s is (onehot(a) - π(·|s)) / temperature, other rows zero."""
    grad = np.zeros_like(theta)
    grad[s] = -softmax_probs(theta, s, temperature)
    grad[s, a] += 1.0
    grad[s] /= temperature
    return grad


class SoftmaxPolicy:
    """π(a|s) = softmax(θ[s]/temperature) with θ of shape (n_states, n_actions)."""

    def __init__(
        self,
        n_states: int,
        n_actions: int = len(Move),
        temperature: float = 1.0,
        theta: FloatArray | None = None,
    ) -> None:
        if n_states < 1 or n_actions < 2:
            raise ValueError(f"need n_states >= 1 and n_actions >= 2, got {n_states}, {n_actions}")
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature}")
        self.temperature = float(temperature)
        if theta is None:
            self.theta: FloatArray = np.zeros((n_states, n_actions))
        else:
            self.theta = np.array(theta, dtype=np.float64)
            if self.theta.shape != (n_states, n_actions):
                raise ValueError(f"theta shape {self.theta.shape} != {(n_states, n_actions)}")

    @property
    def n_states(self) -> int:
        return int(self.theta.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.theta.shape[1])

    def probs(self, s: int) -> FloatArray:
        return softmax_probs(self.theta, s, self.temperature)

    def sample(self, s: int, rng: np.random.Generator) -> int:
        return int(rng.choice(self.n_actions, p=self.probs(s)))

    def greedy(self, s: int) -> int:
        """The most preferred action (lowest index on ties)."""
        return int(np.argmax(self.theta[s]))

    def grad_log_prob(self, s: int, a: int) -> FloatArray:
        return grad_log_softmax(self.theta, s, a, self.temperature)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready snapshot, so a server can store model versions."""
        return {
            "kind": "softmax_tabular",
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "temperature": self.temperature,
            "theta": self.theta.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SoftmaxPolicy:
        return cls(
            n_states=int(d["n_states"]),
            n_actions=int(d["n_actions"]),
            temperature=float(d["temperature"]),
            theta=np.asarray(d["theta"], dtype=np.float64),
        )
