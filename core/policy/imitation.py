"""Alg 3 (the paper's "Learning π_abstract", which trains the low-level π_actual): imitation of P.

Sample a goal g and a parameter φ, set the simulator to φ, roll out the expert P
and push (features, P's action) into a replay buffer; regress with MSE on
batches. Plain behaviour cloning drifts on Push (P is a state machine with
sharp mode switches), so after the expert rounds we add DAgger rounds: roll out
the learner (mixed with P with a decaying probability) and label every visited
state with P's action. The conditioning φ is, with probability
`mismatch_prob`, a random candidate rather than the truth, labelled with P
*believing* that φ: preference clips run π_actual conditioned on wrong
candidates, and it must then behave as P would.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from core.envs import TaskEnv
from core.policy.features import at_stroke_end, policy_features
from core.policy.network import NumpyMLP, PolicyNet
from core.tasks import make_env, phi_option, phi_range
from core.types import FloatArray, Task, check_task

Actor = Callable[[FloatArray], FloatArray]


@dataclass(frozen=True)
class ImitationConfig:
    """Hyper-parameters of Alg 3 with DAgger relabelling."""

    expert_episodes: int = 80
    """Episodes rolled out by P (round 0, plain behaviour cloning data)."""
    dagger_rounds: int = 3
    """Rounds of learner rollouts labelled by P after the expert round."""
    dagger_episodes: int = 40
    """Episodes per DAgger round."""
    expert_mix: float = 0.5
    """Probability of executing P's action in DAgger round 1; it halves each round."""
    mismatch_prob: float = 0.3
    """Probability that an episode's conditioning φ is a random value, not the truth."""
    epochs: int = 30
    """Passes over the aggregated buffer after each round."""
    batch_size: int = 256
    """Samples per Adam step."""
    lr: float = 1e-3
    """Adam learning rate."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the policy MLP."""
    members: int = 1
    """Ensemble size: independently initialised MLPs whose outputs are averaged."""
    end_weight: float = 1.0
    """Loss weight of samples at the end of a stroke (Push: touching the cube in the end
    zone), where stopping x_0 at the right point decides where the cube ends."""
    seed: int = 0
    """Seeds env resets, φ sampling and minibatch order."""

    def __post_init__(self) -> None:
        if self.expert_episodes < 1 or self.dagger_rounds < 0 or self.dagger_episodes < 1:
            raise ValueError(
                "need expert_episodes >= 1, dagger_rounds >= 0, dagger_episodes >= 1, got "
                f"{self.expert_episodes}, {self.dagger_rounds}, {self.dagger_episodes}"
            )
        if not 0.0 <= self.expert_mix <= 1.0 or not 0.0 <= self.mismatch_prob <= 1.0:
            raise ValueError(
                f"expert_mix and mismatch_prob must be in [0, 1], got "
                f"{self.expert_mix}, {self.mismatch_prob}"
            )
        if self.members < 1:
            raise ValueError(f"members must be >= 1, got {self.members}")
        if not self.end_weight > 0:
            raise ValueError(f"end_weight must be > 0, got {self.end_weight}")
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError(
                f"need epochs, batch_size >= 1 and lr > 0, got {self.epochs}, "
                f"{self.batch_size}, {self.lr}"
            )


@dataclass
class ReplayBuffer:
    """(features, expert action) pairs, grown by rollouts."""

    features: list[FloatArray] = field(default_factory=list)
    actions: list[FloatArray] = field(default_factory=list)
    weights: list[float] = field(default_factory=list)

    def add(self, x: FloatArray, a: FloatArray, weight: float = 1.0) -> None:
        if a.shape != (3,):
            raise ValueError(f"actions must have shape (3,), got {a.shape}")
        self.features.append(x)
        self.actions.append(a)
        self.weights.append(float(weight))

    def __len__(self) -> int:
        return len(self.actions)

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.as_tensor(np.stack(self.features), dtype=torch.float32)
        y = torch.as_tensor(np.stack(self.actions), dtype=torch.float32)
        return x, y

    def weight_tensor(self) -> torch.Tensor:
        return torch.as_tensor(self.weights, dtype=torch.float32)


def sample_episode(
    task: Task, rng: np.random.Generator, mismatch_prob: float
) -> tuple[int, float, float]:
    """(reset seed, true φ, conditioning φ) of one training episode."""
    lo, hi = phi_range(task)
    phi = float(rng.uniform(lo, hi))
    cond = float(rng.uniform(lo, hi)) if rng.random() < mismatch_prob else phi
    return int(rng.integers(2**31 - 1)), phi, cond


def collect_episode(
    env: TaskEnv,
    task: Task,
    seed: int,
    phi: float,
    cond_phi: float,
    buffer: ReplayBuffer,
    learner: Actor | None,
    expert_prob: float,
    rng: np.random.Generator,
    end_weight: float = 1.0,
) -> bool:
    """Roll out one episode, labelling every state with P's action believing `cond_phi`.

    Executes P's action with probability `expert_prob` per tick, else the learner's
    (P always when there is no learner). Returns the episode's success.
    """
    obs, _ = env.reset(seed=seed, options={phi_option(task): phi})
    info: dict[str, object] = {"is_success": False}
    for _ in range(env.max_steps):
        x = policy_features(task, obs, cond_phi)
        label = env.expert_action(cond_phi).astype(np.float64)
        buffer.add(x, label, end_weight if at_stroke_end(task, x) else 1.0)
        if learner is None or rng.random() < expert_prob:
            action = label
        else:
            action = np.clip(learner(x), -1.0, 1.0)
        obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
        if terminated or truncated:
            break
    return bool(info["is_success"])


def fit_policy(
    net: PolicyNet,
    buffer: ReplayBuffer,
    cfg: ImitationConfig,
    gen: torch.Generator,
    epochs: int,
) -> float:
    """MSE regression of P's actions on the whole buffer; returns the last epoch's loss."""
    x, y = buffer.tensors()
    w = buffer.weight_tensor()
    w = w / w.mean()
    net.fit_normaliser(x)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    net.train()
    last = float("nan")
    for _ in range(epochs):
        order = torch.randperm(x.shape[0], generator=gen)
        total = 0.0
        for start in range(0, x.shape[0], cfg.batch_size):
            idx = order[start : start + cfg.batch_size]
            # Each member regresses P's action on its own: its loss has no other member in it.
            err = ((net.member_outputs(x[idx]) - y[idx]) ** 2).mean(dim=2).mean(dim=0)
            loss = (w[idx] * err).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        last = total / x.shape[0]
    net.eval()
    return last


@dataclass
class ImitationResult:
    """The trained network and what training saw."""

    net: PolicyNet
    samples: int
    losses: list[float]
    expert_success_rate: float


def train_policy(task: str, cfg: ImitationConfig, progress: bool = False) -> ImitationResult:
    """Alg 3 plus DAgger: returns π_actual's network for `task`."""
    t = check_task(task)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    env = make_env(t)
    buffer = ReplayBuffer()
    successes = []
    for _ in tqdm(range(cfg.expert_episodes), desc=f"{t}: expert rollouts", disable=not progress):
        seed, phi, cond = sample_episode(t, rng, cfg.mismatch_prob)
        ok = collect_episode(env, t, seed, phi, cond, buffer, None, 1.0, rng, cfg.end_weight)
        if cond == phi:
            successes.append(ok)
    probe = policy_features(t, env.reset(seed=0)[0], 0.5)
    net = PolicyNet(probe.shape[0], cfg.hidden, cfg.members)
    losses = [fit_policy(net, buffer, cfg, gen, cfg.epochs)]
    for k in range(cfg.dagger_rounds):
        learner = NumpyMLP(net)
        mix = cfg.expert_mix * 0.5**k
        for _ in tqdm(
            range(cfg.dagger_episodes), desc=f"{t}: DAgger round {k + 1}", disable=not progress
        ):
            seed, phi, cond = sample_episode(t, rng, cfg.mismatch_prob)
            collect_episode(env, t, seed, phi, cond, buffer, learner, mix, rng, cfg.end_weight)
        losses.append(fit_policy(net, buffer, cfg, gen, cfg.epochs))
    env.close()
    rate = float(np.mean(successes)) if successes else float("nan")
    return ImitationResult(net, len(buffer), losses, rate)
