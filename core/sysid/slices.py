"""Trajectory slices τ = (s_{t-h}, a_{t-h}, ..., s_{t-1}, a_{t-1}) for SI/OSI (paper §4.2).

Which parts of the observation go in a slice decides whether φ is identifiable:
- Wipe (desk height): tool-tip position, bias-corrected tool force and the
  commanded x_0. In contact the tool's height and the measured force against
  the commanded x_0 (admittance K_z·(x_d - x_0) = F) reveal where the desk is.
- Push (cube mass): the same plus the cube's position. While pushing, the
  force on the tool is the cube's friction μ·m·g, and the cube's motion
  against the pusher's shows how hard it is to move.
Joint angles are left out: they repeat the tool pose and make the input larger.
The action a_t is the normalised x_0 velocity the controller commanded.
"""

from __future__ import annotations

import numpy as np

from core.envs import TaskEnv
from core.policy.controller import LowLevelController
from core.tasks import make_env, task_spec
from core.tasks.candidates import CandidateSet
from core.types import FloatArray

HISTORY = 3
"""h, the number of (state, action) pairs per slice (paper §5.3)."""


def slice_state(task: str, obs: FloatArray) -> FloatArray:
    """The observation parts a slice keeps for `task` (see the module docstring)."""
    spec = task_spec(task)
    fields = spec.env_class.OBS
    return np.concatenate([obs[..., fields[name]] for name in spec.slice_fields], axis=-1)


def state_dim(task: str) -> int:
    spec = task_spec(task)
    fields = spec.env_class.OBS
    return sum(fields[n].stop - fields[n].start for n in spec.slice_fields)


def run_slices(
    task: str, observations: FloatArray, actions: FloatArray, h: int = HISTORY
) -> FloatArray:
    """Slices of a recorded run (e.g. a `PreferenceRun`'s observations and actions)."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.shape[0] == 0:
        return np.zeros((0, h * (state_dim(task) + 3)))
    return make_slices(slice_state(task, obs), actions, h)


def slice_dim(task: str, h: int = HISTORY) -> int:
    """Input size of SI/OSI for `task`: h · (state + 3 action values)."""
    return h * (state_dim(task) + 3)


def make_slices(states: FloatArray, actions: FloatArray, h: int = HISTORY) -> FloatArray:
    """Stack every window of h consecutive (state, action) pairs: (T-h+1, h·(S+3))."""
    s, a = np.asarray(states, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    if s.ndim != 2 or a.ndim != 2 or a.shape[1] != 3 or s.shape[0] != a.shape[0]:
        raise ValueError(f"need states (T, S) and actions (T, 3), got {s.shape} and {a.shape}")
    if h < 1:
        raise ValueError(f"h must be >= 1, got {h}")
    pairs = np.hstack((s, a))
    t = pairs.shape[0]
    if t < h:
        return np.zeros((0, h * pairs.shape[1]))
    return np.stack([pairs[i : i + h].reshape(-1) for i in range(t - h + 1)])


def rollout_slices(
    env: TaskEnv,
    controller: LowLevelController,
    phi: float,
    belief: float,
    seed: int,
    ticks: int | None = None,
    options: dict[str, object] | None = None,
    h: int = HISTORY,
) -> FloatArray:
    """Slices of one episode in an env with φ = `phi`, the controller believing `belief`.

    The episode runs its full length (`ticks`, default the env's `max_steps`) past
    success: a wipe goal next to the start is reached before the sponge touches a low
    desk, and stopping there would leave SI nothing that depends on φ.
    """
    task = env.task
    obs, _ = env.reset(seed=seed, options=task_spec(task).reset_options(phi, **(options or {})))
    states, actions = [], []
    for _ in range(ticks or env.max_steps):
        a = controller.action(env, obs, belief)
        states.append(slice_state(task, obs))
        actions.append(np.asarray(a, dtype=np.float64))
        obs, _, _, truncated, _ = env.step(a)
        if truncated:
            break
    return make_slices(np.array(states), np.array(actions), h)


PROBE_ROLLOUTS = 1
"""Whole episodes of a session's world (the controller believing the prior) whose slices
SI reads and Eq 2/3 fine-tunes on: the session's probe, in the experiments and the server
alike. Three were tried (one layout's fine-tuning did not carry to fresh rollouts of
heavy cubes): better on tuning seed 1 and on Fig 4b's desk, not on the evaluation seeds'
cube mass, so not kept (docs/learning.md, "The probe")."""
HELDOUT_ROLLOUTS = 2
"""Fresh rollouts of a session's world (other seeds) that the fine-tuned SI is scored on."""


def probe_seeds(session_seed: int) -> list[int]:
    """The probe's episode seeds: the session's own seed, then ones drawn from it."""
    more = np.random.default_rng([session_seed, 13]).integers(2**31 - 1, size=PROBE_ROLLOUTS - 1)
    return [session_seed, *(int(s) for s in more)]


def heldout_seeds(session_seed: int, rollouts: int = HELDOUT_ROLLOUTS) -> list[int]:
    """Held-out rollout seeds drawn from the session's seed, never one of the probe's."""
    probe = set(probe_seeds(session_seed))
    seeds = np.random.default_rng([session_seed, 11]).integers(2**31 - 1, size=rollouts)
    return [int(s) for s in seeds if int(s) not in probe]


def candidate_targets(candidates: CandidateSet, phi: FloatArray) -> FloatArray:
    """SI's training target for continuous φ: the two candidates around each φ, weighted
    by linear interpolation (N, K), so the target's mean over Φ is φ itself. A φ on a
    candidate gets the one-hot of Alg 1; φ outside Φ's range gets the end candidate."""
    v = candidates.values
    p = np.clip(np.asarray(phi, dtype=np.float64), v[0], v[-1])
    hi = np.clip(np.searchsorted(v, p, side="right"), 1, len(v) - 1)
    lo = hi - 1
    w_hi = (p - v[lo]) / (v[hi] - v[lo])
    out = np.zeros((p.size, len(v)))
    rows = np.arange(p.size)
    out[rows, lo] = 1.0 - w_hi
    out[rows, hi] += w_hi
    return out


def collect_si_dataset(
    task: str,
    controller: LowLevelController,
    candidates: CandidateSet,
    episodes: int,
    rng: np.random.Generator,
    belief_mismatch: float = 0.5,
    stride: int = 2,
) -> tuple[FloatArray, FloatArray]:
    """D = {(τ_i, φ_i)}: slices from `episodes` rollouts with φ drawn uniformly from the
    continuous range Φ covers (Yu et al. 2017 randomise φ continuously; Φ stays the
    finite set SI predicts over, `candidate_targets` maps φ onto it).

    The controller believes the true φ, or (with probability `belief_mismatch`) a
    random candidate, as it will while a session's belief is still wrong. Every
    `stride`-th slice is kept. Returns (slices (N, D), true φ (N,)).
    """
    if episodes < 1 or stride < 1:
        raise ValueError(f"need episodes >= 1 and stride >= 1, got {episodes}, {stride}")
    env = make_env(task)
    lo, hi = float(candidates.values[0]), float(candidates.values[-1])
    xs, ys = [], []
    for _ in range(episodes):
        phi = float(rng.uniform(lo, hi))
        belief = (
            float(candidates.values[rng.integers(len(candidates))])
            if rng.random() < belief_mismatch
            else phi
        )
        x = rollout_slices(env, controller, phi, belief, int(rng.integers(2**31 - 1)))[::stride]
        xs.append(x)
        ys.append(np.full(x.shape[0], phi))
    env.close()
    return np.concatenate(xs), np.concatenate(ys)
