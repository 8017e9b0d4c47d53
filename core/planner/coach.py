"""COACH (MacGlashan et al. 2017; paper Eq 1): human feedback f as the advantage.

θ ← θ + α · f · e,  e ← λ · e + ∇log π(a|s)

With λ = 0 the trace is just ∇log π(a|s) and this is Eq 1. The trace is
updated on every step, whatever f is; f = 0 leaves θ unchanged.

`CoachConfig()`'s defaults are exactly that (the paper's COACH on a tabular softmax).
Options, each still θ ← θ + α f e (docs/planner.md, "COACH from a person's budget"):

- `natural=True`: the step direction for the tabular θ is the natural gradient of log π
  (Kakade 2001): for a softmax row it is onehot(a) / π(a|s) (the Fisher metric's
  inverse applied to onehot(a) - π), capped at `natural_clip`. A -1 on an action that
  is already near-certain lowers its preference by α, where the plain gradient's
  α(1 - π(a|s)) is almost nothing (a planner that keeps bumping one wall).
- `features=True`: π_abstract's logits gain w · φ(s, a), φ = (neighbour a is wiped,
  neighbour a is a wall) (`policy.GridFeatures`), shared by all cells. w follows the
  plain gradient of log π, or with `natural` the same step as θ: φ(s, a) / π(a|s), the
  chosen logit's gradient scaled alike (with the plain gradient a -1 on a wall bump
  barely moves w when bumping is near-certain, and the wall weight lags the revisit one).
- `replay=K`: after each non-zero verdict, the K verdicts before it are applied again
  (λ = 0) at the current policy (a small replay of recent feedback, as Deep COACH does).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from core.humans.base import validate_feedback
from core.planner.policy import GridFeatures, SoftmaxPolicy, grad_log_softmax, softmax_probs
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
    natural: bool = False
    """Step θ along the natural gradient onehot(a)/π(a|s) instead of ∇log π (see above)."""
    natural_clip: float = 4.0
    """Cap on 1/π(a|s) in the natural step (a +1 on a rare action moves θ by ≤ α·cap)."""
    features: bool = False
    """π_abstract has the shared wiped/wall features w · φ(s, a) besides the table θ."""
    replay: int = 0
    """Recent non-zero verdicts re-applied after each new one (0: none, Eq 1 alone)."""
    bound: float | None = None
    """Clip θ (and w) to [-bound, bound] after each step (projected Eq 1); None: no bound."""
    on_desk: bool = False
    """π_abstract picks only goals on the desk (moves into a wall get probability 0);
    needs `features`, which say where the walls are."""

    def __post_init__(self) -> None:
        if not self.alpha > 0:
            raise ValueError(f"alpha must be > 0, got {self.alpha}")
        if not 0.0 <= self.trace_decay < 1.0:
            raise ValueError(f"trace_decay must be in [0, 1), got {self.trace_decay}")
        if not self.temperature > 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")
        if not self.natural_clip >= 1:
            raise ValueError(f"natural_clip must be >= 1, got {self.natural_clip}")
        if isinstance(self.replay, bool) or not isinstance(self.replay, int) or self.replay < 0:
            raise ValueError(f"replay must be an int >= 0, got {self.replay!r}")
        if self.bound is not None and not self.bound > 0:
            raise ValueError(f"bound must be > 0 or None, got {self.bound}")
        if self.on_desk and not self.features:
            raise ValueError("on_desk needs features=True (they say which moves are walls)")

    def policy(self, n_states: int, rows: int, cols: int) -> SoftmaxPolicy:
        """A fresh (uniform) π_abstract of this parameterisation for an R x C grid."""
        feats = GridFeatures(rows, cols) if self.features else None
        return SoftmaxPolicy(
            n_states, temperature=self.temperature, features=feats, on_desk=self.on_desk
        )


COACH_VARIANTS: dict[str, CoachConfig] = {
    "coach": CoachConfig(),
    "natural": CoachConfig(alpha=1.0, natural=True),
    "features": CoachConfig(alpha=1.0, features=True),
    "natural_features": CoachConfig(alpha=1.0, natural=True, features=True),
    "logit_features_bounded": CoachConfig(
        alpha=1.0, natural=True, natural_clip=1.0, features=True, bound=5.0
    ),
    "logit_features_bounded_on_desk": CoachConfig(
        alpha=1.0, natural=True, natural_clip=1.0, features=True, bound=5.0, on_desk=True
    ),
}
"""Named COACH configurations. "coach" is the paper's (Eq 1, α = 0.3: `CoachConfig()`).
"logit_features_bounded" is the natural step with its 1/π factor capped at 1, so each
verdict moves the chosen move's logit by exactly α f (θ[s, a] and w · φ(s, a)), with the
shared wiped/wall features and θ, w bounded to ±5: picked on the tuning seeds
(docs/planner.md, "COACH from a person's budget"). "..._on_desk" is the same with goals
on the desk only (`CoachConfig.on_desk`)."""

DEFAULT_ONLINE_VARIANT = "logit_features_bounded_on_desk"
"""The variant a server's study uses unless it names another (docs/planner.md)."""

UNTRAINED_VARIANT = "untrained"
"""A study variant with COACH switched off: the uniform planner, the reference."""
UNTRAINED_ON_DESK_VARIANT = "untrained_on_desk"
"""COACH switched off, goals on the desk only: the uniform planner over the moves the
default variant can make, the fair reference for it."""

UNTRAINED_VARIANTS: dict[str, CoachConfig] = {
    UNTRAINED_VARIANT: CoachConfig(),
    UNTRAINED_ON_DESK_VARIANT: COACH_VARIANTS[DEFAULT_ONLINE_VARIANT],
}
"""Untrained references -> the configuration whose (never updated) policy they run."""

ONLINE_VARIANTS: tuple[str, ...] = (*COACH_VARIANTS, *UNTRAINED_VARIANTS)
"""What a server's study may name as its COACH variant."""


def coach_variant(name: str) -> CoachConfig:
    """The CoachConfig of a named variant; ValueError for an unknown name."""
    try:
        return COACH_VARIANTS[name]
    except KeyError:
        raise ValueError(
            f"unknown COACH variant {name!r}; known: {sorted(COACH_VARIANTS)}"
        ) from None


def online_variant(name: str) -> tuple[CoachConfig, bool]:
    """The CoachConfig a study's variant runs and whether COACH updates it (False for the
    untrained references); ValueError for an unknown name."""
    if name in UNTRAINED_VARIANTS:
        return UNTRAINED_VARIANTS[name], False
    return coach_variant(name), True


def coach_update(
    theta: FloatArray,
    trace: FloatArray,
    state: int,
    action: int,
    feedback: int,
    cfg: CoachConfig,
) -> tuple[FloatArray, FloatArray]:
    """One COACH step on a tabular θ; returns (new θ, new e) and never mutates its inputs.

    With `cfg`'s defaults this is Eq 1. `cfg.features` needs the feature weights: use
    `coach_step` on a SoftmaxPolicy.
    """
    if cfg.features:
        raise ValueError("coach_update is for a tabular θ; use coach_step for features")
    f = validate_feedback(feedback)
    if cfg.natural:
        grad = _natural_direction(
            softmax_probs(theta, state, cfg.temperature), theta, state, action, cfg
        )
    else:
        grad = grad_log_softmax(theta, state, action, cfg.temperature)
    new_trace = cfg.trace_decay * trace + grad
    new_theta = theta + cfg.alpha * f * new_trace if f else theta.copy()
    if cfg.bound is not None:
        new_theta = np.clip(new_theta, -cfg.bound, cfg.bound)
    return new_theta, new_trace


def _natural_direction(
    probs: FloatArray, theta: FloatArray, state: int, action: int, cfg: CoachConfig
) -> FloatArray:
    grad = np.zeros_like(theta)
    grad[state, action] = min(1.0 / max(float(probs[action]), 1e-12), cfg.natural_clip)
    grad[state] /= cfg.temperature
    return grad


def step_direction(policy: SoftmaxPolicy, state: int, action: int, cfg: CoachConfig) -> FloatArray:
    """e's increment for (s, a) as a flat vector over `policy`'s parameters (θ, then w)."""
    if not cfg.natural:
        g_theta = policy.grad_log_prob(state, action).reshape(-1)
        if policy.features is None:
            return g_theta
        return np.concatenate([g_theta, policy.grad_log_prob_w(state, action)])
    probs = policy.probs(state)
    g_theta = _natural_direction(probs, policy.theta, state, action, cfg).reshape(-1)
    if policy.features is None:
        return g_theta
    # The same step for w: along ∇_w logit(s, a) = φ(s, a), scaled by 1/π(a|s).
    scale = min(1.0 / max(float(probs[action]), 1e-12), cfg.natural_clip) / cfg.temperature
    return np.concatenate([g_theta, scale * policy.features.table[state, action]])


def add_to_params(policy: SoftmaxPolicy, delta: FloatArray) -> SoftmaxPolicy:
    """A copy of `policy` with the flat `delta` (θ, then w) added to its parameters."""
    out = policy.copy()
    n = policy.theta.size
    out.theta = policy.theta + delta[:n].reshape(policy.theta.shape)
    if policy.features is not None:
        out.w = policy.w + delta[n:]
    return out


def _bounded(policy: SoftmaxPolicy, bound: float | None) -> SoftmaxPolicy:
    if bound is not None:
        policy.theta = np.clip(policy.theta, -bound, bound)
        policy.w = np.clip(policy.w, -bound, bound)
    return policy


def coach_step(
    policy: SoftmaxPolicy,
    trace: FloatArray,
    state: int,
    action: int,
    feedback: int,
    cfg: CoachConfig,
) -> tuple[SoftmaxPolicy, FloatArray]:
    """One COACH step θ ← θ + α f e, e ← λ e + direction, on any SoftmaxPolicy.

    `trace` is flat over the policy's parameters (`policy.n_params`). Returns a new
    policy and trace; never mutates its inputs. On a tabular policy with `cfg`'s
    defaults this equals `coach_update` (Eq 1).
    """
    f = validate_feedback(feedback)
    if (policy.features is not None) != cfg.features:
        raise ValueError(f"policy features {policy.features is not None} != cfg.features")
    new_trace = cfg.trace_decay * trace + step_direction(policy, state, action, cfg)
    if not f:
        return policy.copy(), new_trace
    return _bounded(add_to_params(policy, cfg.alpha * f * new_trace), cfg.bound), new_trace


def replay_verdicts(
    policy: SoftmaxPolicy, verdicts: list[tuple[int, int, int]], cfg: CoachConfig
) -> SoftmaxPolicy:
    """Re-apply recent verdicts (state, action, f), oldest first, each as a λ = 0 step."""
    zero_trace = replace(cfg, trace_decay=0.0)
    for s, a, f in verdicts:
        policy, _ = coach_step(policy, np.zeros(policy.n_params), s, a, f, zero_trace)
    return policy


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
        if (policy.features is not None) != cfg.features:
            raise ValueError(f"policy features {policy.features is not None} != cfg.features")
        self.policy = policy
        self.cfg = cfg
        self.trace: FloatArray = np.zeros(policy.n_params)
        self.history: deque[_Step] = deque(maxlen=history)
        self.verdicts: deque[tuple[int, int, int]] = deque(maxlen=max(cfg.replay, 1))
        """The latest non-zero verdicts (state, action, f), for `cfg.replay`."""

    @classmethod
    def fresh(cls, n_states: int, cfg: CoachConfig | None = None) -> CoachLearner:
        """A learner with θ = 0 (a uniform policy)."""
        cfg = CoachConfig() if cfg is None else cfg
        if cfg.features:
            raise ValueError("features need the grid: build the policy with cfg.policy(...)")
        return cls(SoftmaxPolicy(n_states, temperature=cfg.temperature), cfg)

    @property
    def theta(self) -> FloatArray:
        return self.policy.theta

    def start_episode(self) -> None:
        """Clear the trace and history: credit never crosses an episode boundary."""
        self.trace = np.zeros(self.policy.n_params)
        self.history.clear()

    def update(self, state: int, action: int, feedback: int) -> None:
        """Apply feedback on the step just taken; call it every step (f = 0 if silent)."""
        self.policy, self.trace = coach_step(
            self.policy, self.trace, state, action, feedback, self.cfg
        )
        self.history.append(_Step(state, action, self.trace))
        self._replay(state, action, feedback)

    def _replay(self, state: int, action: int, feedback: int) -> None:
        if not self.cfg.replay or not feedback:
            return
        self.policy = replay_verdicts(self.policy, list(self.verdicts), self.cfg)
        self.verdicts.append((state, action, int(feedback)))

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
            self.policy = _bounded(
                add_to_params(self.policy, self.cfg.alpha * f * past.trace), self.cfg.bound
            )
            self._replay(past.state, past.action, f)
