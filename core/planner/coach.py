"""COACH (MacGlashan et al. 2017; paper Eq 1): human feedback f as the advantage.

θ ← θ + α · f · e,  e ← λ · e + ∇log π(a|s)

With λ = 0 the trace is just ∇log π(a|s) and this is Eq 1. The trace is
updated on every step, whatever f is; f = 0 leaves θ unchanged.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from core.humans.base import validate_feedback
from core.planner.policy import SoftmaxPolicy, grad_log_softmax
from core.types import FloatArray


@dataclass(frozen=True)
class CoachConfig:
    """COACH hyper-parameters.

    The defaults teach a 4x4 grid to >= 0.9 coverage within 30 episodes of
    scripted feedback; a larger α/temperature² learns faster at first but
    collapses the softmax in dead-end cells, where every move earns -1.
    """

    alpha: float = 0.3
    """Learning rate α of Eq 1; the logits move by α/temperature² per unit of f."""
    trace_decay: float = 0.0
    """Eligibility-trace decay λ in [0, 1); 0 credits feedback to the latest action only."""
    temperature: float = 1.0
    """Softmax temperature of π_abstract (π ∝ exp(θ/temperature))."""

    def __post_init__(self) -> None:
        if not self.alpha > 0:
            raise ValueError(f"alpha must be > 0, got {self.alpha}")
        if not 0.0 <= self.trace_decay < 1.0:
            raise ValueError(f"trace_decay must be in [0, 1), got {self.trace_decay}")
        if not self.temperature > 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")


def coach_update(
    theta: FloatArray,
    trace: FloatArray,
    state: int,
    action: int,
    feedback: int,
    cfg: CoachConfig,
) -> tuple[FloatArray, FloatArray]:
    """One COACH step; returns (new θ, new e) and never mutates its inputs."""
    f = validate_feedback(feedback)
    new_trace = cfg.trace_decay * trace + grad_log_softmax(theta, state, action, cfg.temperature)
    new_theta = theta + cfg.alpha * f * new_trace if f else theta.copy()
    return new_theta, new_trace


@dataclass(frozen=True)
class _Step:
    state: int
    action: int
    trace: FloatArray  # e right after this step: what on-time feedback would have used


class CoachLearner:
    """A SoftmaxPolicy taught by COACH, with a short history for late feedback.

    A person often judges a step after the planner has moved on. Each step's
    trace is kept, so `update_delayed(f, k)` applies f exactly as if it had
    arrived with the step k steps ago (k = 0 is the latest step).
    """

    def __init__(self, policy: SoftmaxPolicy, cfg: CoachConfig, history: int = 8) -> None:
        if policy.temperature != cfg.temperature:
            raise ValueError(
                f"policy temperature {policy.temperature} != cfg.temperature {cfg.temperature}"
            )
        if history < 1:
            raise ValueError(f"history must be >= 1, got {history}")
        self.policy = policy
        self.cfg = cfg
        self.trace: FloatArray = np.zeros_like(policy.theta)
        self.history: deque[_Step] = deque(maxlen=history)

    @classmethod
    def fresh(cls, n_states: int, cfg: CoachConfig | None = None) -> CoachLearner:
        """A learner with θ = 0 (a uniform policy)."""
        cfg = CoachConfig() if cfg is None else cfg
        return cls(SoftmaxPolicy(n_states, temperature=cfg.temperature), cfg)

    def start_episode(self) -> None:
        """Clear the trace and history: credit never crosses an episode boundary."""
        self.trace = np.zeros_like(self.policy.theta)
        self.history.clear()

    def update(self, state: int, action: int, feedback: int) -> None:
        """Apply feedback on the step just taken; call it every step (f = 0 if silent)."""
        self.policy.theta, self.trace = coach_update(
            self.policy.theta, self.trace, state, action, feedback, self.cfg
        )
        self.history.append(_Step(state, action, self.trace))

    def update_delayed(self, feedback: int, steps_back: int) -> None:
        """Credit feedback to the step `steps_back` steps before the latest one.

        θ ← θ + α f e_{t-k}, using the trace stored with that step; the
        current trace is left as is. With λ = 0 this is Eq 1 on (s_{t-k}, a_{t-k}).
        """
        f = validate_feedback(feedback)
        if not 0 <= steps_back < len(self.history):
            raise ValueError(
                f"steps_back must be in 0..{len(self.history) - 1} (history held), got {steps_back}"
            )
        if f:
            past = self.history[-1 - steps_back]
            self.policy.theta = self.policy.theta + self.cfg.alpha * f * past.trace
