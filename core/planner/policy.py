"""π_abstract: a softmax over per-state action preferences θ, optionally plus shared features.

Tabular (the paper's): logits(s) = θ[s]. With `GridFeatures` the logits gain a term
shared by every cell: logits(s, a) = θ[s, a] + w · φ(s, a), where φ(s, a) says whether
the neighbour in direction a is already wiped or is a wall. Both facts are in the state
already (the state index is cell and wiped-or-wall mask); the features only let one
verdict on a revisit or a wall bump count in every cell instead of one state of 256.

`on_desk=True` (with features) makes π_abstract pick only goals on the desk: a move into
a wall gets probability 0. π_abstract chooses the next goal *cell* for π_actual, and
beyond the desk's edge there is none; in a dead end (every neighbour wiped or a wall) a
person's -1 falls on revisits and bumps alike, and without the mask nothing the
feedback says makes the planner leave by a revisit rather than bump again
(docs/planner.md, "Goals on the desk").
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.planner.grid import Move
from core.types import FloatArray

N_FEATURES = 2
"""φ(s, a): (neighbour in direction a is wiped, neighbour in direction a is a wall)."""


@functools.cache
def feature_table(rows: int, cols: int) -> FloatArray:
    """φ(s, a) for every state and move, (states, moves, N_FEATURES), read-only: built once
    per grid size (its loops cost ~4 ms on a 3 x 3 grid, and the server rebuilds a
    session's policy for every update and every look at its likely moves)."""
    n_moves = len(Move)
    table = np.zeros((rows * cols * (1 << n_moves), n_moves, N_FEATURES))
    for r in range(rows):
        for c in range(cols):
            for mask in range(1 << n_moves):
                s = (r * cols + c) * (1 << n_moves) + mask
                for move in Move:
                    dr, dc = move.delta
                    wall = not (0 <= r + dr < rows and 0 <= c + dc < cols)
                    blocked = bool(mask >> move & 1)
                    table[s, move] = (float(blocked and not wall), float(wall))
    table.flags.writeable = False
    return table


class GridFeatures:
    """φ(s, a) for the grid world's states s = cell * 16 + wiped-or-wall mask."""

    def __init__(self, rows: int, cols: int) -> None:
        if rows < 1 or cols < 1:
            raise ValueError(f"need rows, cols >= 1, got {rows}, {cols}")
        self.rows, self.cols = int(rows), int(cols)
        self.table: FloatArray = feature_table(self.rows, self.cols)

    @property
    def n_states(self) -> int:
        return int(self.table.shape[0])

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "grid_wiped_wall", "rows": self.rows, "cols": self.cols}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GridFeatures:
        if d.get("kind") != "grid_wiped_wall":
            raise ValueError(f"unknown feature kind {d.get('kind')!r}")
        return cls(int(d["rows"]), int(d["cols"]))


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
    """π(a|s) = softmax(logits(s)/temperature), θ of shape (n_states, n_actions).

    logits(s) = θ[s], plus φ(s, ·) @ w when `features` are given (w of length N_FEATURES).
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int = len(Move),
        temperature: float = 1.0,
        theta: FloatArray | None = None,
        features: GridFeatures | None = None,
        w: FloatArray | None = None,
        on_desk: bool = False,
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
        if features is not None and (features.n_states, len(Move)) != (n_states, n_actions):
            raise ValueError(
                f"features cover {features.n_states} states x {len(Move)} moves, "
                f"the policy {n_states} x {n_actions}"
            )
        if w is not None and features is None:
            raise ValueError("feature weights w need features")
        if on_desk and features is None:
            raise ValueError("on_desk needs the grid's features (which moves are walls)")
        self.features = features
        self.on_desk = bool(on_desk)
        self._off_desk: NDArray[np.bool_] | None = None
        if on_desk and features is not None:
            wall = features.table[:, :, 1] > 0
            # A 1-cell desk has no move onto it: keep its moves rather than none at all.
            self._off_desk = wall & ~wall.all(axis=1, keepdims=True)
        self.w: FloatArray = (
            np.zeros(N_FEATURES) if w is None else np.array(w, dtype=np.float64).reshape(-1)
        )
        if self.w.shape != (N_FEATURES,):
            raise ValueError(f"w must have {N_FEATURES} entries, got {self.w.shape}")

    @property
    def n_states(self) -> int:
        return int(self.theta.shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.theta.shape[1])

    @property
    def n_params(self) -> int:
        """θ's entries, then w's when there are features (the flat parameter vector)."""
        return self.theta.size + (self.w.size if self.features is not None else 0)

    def logits(self, s: int) -> FloatArray:
        """θ[s] (+ φ(s, ·) @ w); -inf for the moves off the desk when `on_desk`."""
        if self.features is None:
            return self.theta[s]
        z = self.theta[s] + self.features.table[s] @ self.w
        if self._off_desk is not None:
            z = np.where(self._off_desk[s], -np.inf, z)
        return z

    def probs(self, s: int) -> FloatArray:
        if self.features is None:
            return softmax_probs(self.theta, s, self.temperature)
        z = self.logits(s) / self.temperature
        e = np.exp(z - z.max())
        return e / e.sum()

    def sample(self, s: int, rng: np.random.Generator) -> int:
        return int(rng.choice(self.n_actions, p=self.probs(s)))

    def greedy(self, s: int) -> int:
        """The most preferred action (lowest index on ties)."""
        return int(np.argmax(self.logits(s)))

    def grad_log_prob(self, s: int, a: int) -> FloatArray:
        """∇_θ log π(a|s) (θ only; see `grad_log_prob_w` for the feature weights)."""
        if self.features is None:
            return grad_log_softmax(self.theta, s, a, self.temperature)
        grad = np.zeros_like(self.theta)
        grad[s] = -self.probs(s)
        grad[s, a] += 1.0
        grad[s] /= self.temperature
        return grad

    def grad_log_prob_w(self, s: int, a: int) -> FloatArray:
        """∇_w log π(a|s) = (φ(s, a) - Σ_b π(b|s) φ(s, b)) / temperature (0 without features)."""
        if self.features is None:
            return np.zeros_like(self.w)
        phi = self.features.table[s]
        return (phi[a] - self.probs(s) @ phi) / self.temperature

    def copy(self) -> SoftmaxPolicy:
        return SoftmaxPolicy(
            self.n_states,
            self.n_actions,
            self.temperature,
            self.theta,
            self.features,
            self.w if self.features is not None else None,
            self.on_desk,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready snapshot, so a server can store model versions."""
        d: dict[str, Any] = {
            "kind": "softmax_tabular",
            "n_states": self.n_states,
            "n_actions": self.n_actions,
            "temperature": self.temperature,
            "theta": self.theta.tolist(),
        }
        if self.features is not None:
            d["features"] = self.features.to_dict()
            d["w"] = self.w.tolist()
        if self.on_desk:
            d["on_desk"] = True
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SoftmaxPolicy:
        return cls(
            n_states=int(d["n_states"]),
            n_actions=int(d["n_actions"]),
            temperature=float(d["temperature"]),
            theta=np.asarray(d["theta"], dtype=np.float64),
            features=GridFeatures.from_dict(d["features"]) if d.get("features") else None,
            w=np.asarray(d["w"], dtype=np.float64) if d.get("features") else None,
            on_desk=bool(d.get("on_desk", False)),
        )
