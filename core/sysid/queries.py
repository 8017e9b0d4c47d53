"""Which candidates a preference query shows (Alg 2 line 2): uniform, belief or infogain.

One function, `select_query`, is what `PreferenceSession.propose` and the server's
`_propose` call, so an experiment and a study ask the same questions.

- 'uniform': N distinct candidates drawn uniformly from Φ (Alg 2 as written).
- 'belief': drawn from SI's current belief b over Φ (without replacement).
- 'infogain': the N-tuple with the largest expected information gain about φ,
  EIG = H(answer) − Σ_k b_k H(answer | φ in cell k), under `AnswerModel`
  (Bıyık et al. 2019, "Asking Easy Questions": information gain, not volume removal).

The answer model. The true φ is continuous; hypothesis k is "φ lies in candidate k's
cell" (the half-way points to its neighbours, clipped to Φ's range), uniform within it.
A teacher prefers the shown candidate closest to φ; with probability ε (the mistake
rate) one of the other shown candidates, uniformly (N = 2: the other one); says "tie"
with probability τ and "can't tell" with probability c whatever φ is. The outcomes are
the N choices, tie and can't tell. ε, τ and c are fitted per participant as the
session goes (`AnswerModelFit`: Beta posteriors, ε by soft EM against the belief the
query was asked under).

Tuples with (nearly) equal information, within `INFO_SLACK` of the best (with a perfect
teacher every pair with the same midpoint splits the cells alike), are ranked by the
belief mass they show: Eq 2/3 over the shown candidates moves log-mass only between
them, so showing the likely ones moves the belief furthest.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.humans.base import PreferenceAnswer
from core.sysid.config import Sampling
from core.types import FloatArray

CELL_POINTS = 16
"""Points per candidate cell at which the closest-candidate rule is evaluated."""
EXHAUSTIVE_MAX = 5000
"""Above this many N-tuples the infogain search is greedy (one candidate at a time)."""
INFO_SLACK = 0.3
"""Tuples whose information gain is within this fraction of the best count as equally
informative; among them the one showing the most belief mass is asked. Chosen on seed 1
(20 sessions a task, 20 answers; docs/learning.md): 0 (the strict maximum), 0.1, 0.3,
0.5; the figure's seed 0 was not used."""


@dataclass(frozen=True)
class AnswerModel:
    """How a participant answers: mistake rate ε, tie rate τ, can't-tell rate c."""

    eps: float = 0.1
    tie: float = 0.0
    cant_tell: float = 0.0
    gap_eps: tuple[float, ...] = ()
    """Mistake rates of tuples whose two closest candidates are 1, 2, ... steps of Φ apart
    (the last entry for wider ones): clips of near candidates look alike, so a person
    errs more on them (`core.experiments.legibility` measures it). Empty: `eps` for all."""

    def __post_init__(self) -> None:
        for name, v in [(n, getattr(self, n)) for n in ("eps", "tie", "cant_tell")] + [
            ("gap_eps", g) for g in self.gap_eps
        ]:
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        if self.tie + self.cant_tell > 1.0:
            raise ValueError(f"tie + cant_tell must be <= 1, got {self.tie} + {self.cant_tell}")


def mistake_rate(model: AnswerModel, shown: Sequence[int]) -> float:
    """The model's mistake rate for a query showing candidate indices `shown`."""
    if not model.gap_eps:
        return model.eps
    gap = int(np.diff(np.sort(np.asarray(shown))).min())
    return model.gap_eps[min(gap, len(model.gap_eps)) - 1]


def cell_points(values: Sequence[float] | FloatArray, m: int = CELL_POINTS) -> FloatArray:
    """(K, m) points spread evenly over each candidate's cell (φ's hypothesis k)."""
    v = np.asarray(values, dtype=np.float64)
    edges = np.concatenate([[v[0]], (v[1:] + v[:-1]) / 2.0, [v[-1]]])
    frac = (np.arange(m) + 0.5) / m
    return edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * frac[None, :]


def closest_fraction(values: Sequence[float] | FloatArray, shown: Sequence[int]) -> FloatArray:
    """(K, N): the share of cell k in which shown candidate i is the closest (ties split)."""
    return _closest_fraction(tuple(float(x) for x in values), tuple(int(i) for i in shown))


@functools.lru_cache(maxsize=4096)
def _closest_fraction(values: tuple[float, ...], shown: tuple[int, ...]) -> FloatArray:
    v = np.asarray(values, dtype=np.float64)
    pts = cell_points(v)
    gaps = np.abs(pts[:, :, None] - v[list(shown)][None, None, :])  # (K, m, N)
    best = np.isclose(gaps, gaps.min(axis=2, keepdims=True), rtol=0.0, atol=1e-12)
    share = best / best.sum(axis=2, keepdims=True)
    out = np.asarray(share.mean(axis=1))
    out.flags.writeable = False
    return out


def outcome_likelihoods(
    values: Sequence[float] | FloatArray, shown: Sequence[int], model: AnswerModel
) -> FloatArray:
    """(K, N + 2): P(outcome | φ in cell k); outcomes are the N choices, tie, can't tell."""
    n = len(shown)
    right = closest_fraction(values, shown)
    eps = mistake_rate(model, shown)
    choice = (1.0 - eps) * right + eps * (1.0 - right) / (n - 1)
    k = right.shape[0]
    scale = 1.0 - model.tie - model.cant_tell
    return np.concatenate(
        [scale * choice, np.full((k, 1), model.tie), np.full((k, 1), model.cant_tell)], axis=1
    )


def _entropy(p: FloatArray, axis: int = -1) -> FloatArray:
    q = np.clip(p, 1e-300, None)
    return np.asarray(-(p * np.log(q)).sum(axis=axis))


def expected_information_gain(
    belief: FloatArray,
    values: Sequence[float] | FloatArray,
    shown: Sequence[int],
    model: AnswerModel,
) -> float:
    """I(answer; k) = H(Σ_k b_k P(·|k)) − Σ_k b_k H(P(·|k)), in nats."""
    b = _normalised(belief)
    lik = outcome_likelihoods(values, shown, model)
    return float(_entropy(b @ lik) - b @ _entropy(lik, axis=1))


def _normalised(belief: FloatArray) -> FloatArray:
    b = np.asarray(belief, dtype=np.float64)
    if b.ndim != 1 or not np.isfinite(b).all() or (b < 0).any() or b.sum() <= 0:
        raise ValueError(f"belief must be a non-negative vector with positive mass, got {b}")
    return np.asarray(b / b.sum())


def _rank(
    belief: FloatArray, values: FloatArray, shown: Sequence[int], model: AnswerModel
) -> tuple[float, float]:
    """(EIG, belief mass shown): the order infogain ranks tuples in."""
    eig = expected_information_gain(belief, values, shown, model)
    return eig, float(belief[list(shown)].sum())


def _pick(ranks: list[tuple[float, float]]) -> int:
    """Index of the most belief mass shown among tuples within `INFO_SLACK` of the best EIG."""
    top = max(r[0] for r in ranks)
    near = [i for i, r in enumerate(ranks) if r[0] >= top * (1.0 - INFO_SLACK) - 1e-12]
    return max(near, key=lambda i: (ranks[i][1], ranks[i][0]))


def infogain_query(
    belief: FloatArray, values: Sequence[float] | FloatArray, n: int, model: AnswerModel
) -> list[int]:
    """The N-tuple (ascending indices) maximising the EIG; exhaustive, or greedy when
    there are more than `EXHAUSTIVE_MAX` tuples."""
    b = _normalised(belief)
    v = np.asarray(values, dtype=np.float64)
    k = v.size
    if not 2 <= n <= k:
        raise ValueError(f"cannot show {n} distinct candidates out of {k}")
    if math.comb(k, n) <= EXHAUSTIVE_MAX:
        combos = list(itertools.combinations(range(k), n))
        return list(combos[_pick([_rank(b, v, c, model) for c in combos])])
    pairs = list(itertools.combinations(range(k), 2))
    best = list(pairs[_pick([_rank(b, v, c, model) for c in pairs])])
    while len(best) < n:
        grown = [sorted([*best, i]) for i in range(k) if i not in best]
        best = grown[_pick([_rank(b, v, c, model) for c in grown])]
    return best


def select_query(
    belief: FloatArray,
    values: Sequence[float] | FloatArray,
    n: int,
    sampling: Sampling,
    rng: np.random.Generator,
    model: AnswerModel | None = None,
) -> list[int]:
    """The N distinct candidate indices a query shows, in the order shown.

    'uniform' and 'belief' draw with `rng` exactly as Alg 2's earlier sampler did;
    'infogain' picks the EIG-maximising tuple under `model` (default `AnswerModel()`)
    and shows it in an order drawn from `rng` (no side always holds the lower φ)."""
    k = len(values)
    if sampling == "uniform":
        return [int(i) for i in rng.choice(k, size=n, replace=False)]
    if sampling == "belief":
        probs = np.asarray(belief, dtype=np.float64) + 1e-6
        return [int(i) for i in rng.choice(k, size=n, replace=False, p=probs / probs.sum())]
    if sampling == "infogain":
        chosen = infogain_query(belief, values, n, model or AnswerModel())
        return [int(chosen[i]) for i in rng.permutation(n)]
    raise ValueError(f"sampling must be 'uniform', 'belief' or 'infogain', got {sampling!r}")


@dataclass
class AnswerModelFit:
    """Beta posteriors on a participant's mistake, tie and can't-tell rates.

    Ties and can't-tells are counted per answer. ε is fitted by soft EM: an answer's
    responsibility of being a mistake, r = ε P_wrong / (ε P_wrong + (1 − ε) P_right)
    with P_right = Σ_k b_k right_k(choice) under the belief the query was asked with,
    adds r to the mistakes and 1 − r to the correct answers. The prior Beta(1, 9)
    (mean 0.1) keeps a few early answers from deciding ε alone."""

    eps_a: float = 1.0
    eps_b: float = 9.0
    tie_a: float = 0.5
    tie_b: float = 9.5
    cant_a: float = 0.5
    cant_b: float = 9.5
    gap_floor: tuple[float, ...] = ()
    """Mistake rates by candidate gap that the fitted ε is never taken below (what the
    clips let a viewer tell apart: docs/legibility.md); empty: one ε for all."""

    def model(self) -> AnswerModel:
        tie = self.tie_a / (self.tie_a + self.tie_b)
        cant = self.cant_a / (self.cant_a + self.cant_b)
        eps = self.eps_a / (self.eps_a + self.eps_b)
        return AnswerModel(eps, tie, cant, tuple(max(eps, g) for g in self.gap_floor))

    def update(
        self,
        belief: FloatArray,
        values: Sequence[float] | FloatArray,
        shown: Sequence[int],
        answer: PreferenceAnswer,
    ) -> None:
        """Account for one answer to a query that showed `shown` under `belief`."""
        is_tie, is_cant = answer.kind == "tie", answer.kind == "cant_tell"
        self.tie_a += is_tie
        self.tie_b += not is_tie
        self.cant_a += is_cant
        self.cant_b += not is_cant
        if not answer.is_choice:
            return
        assert answer.choice is not None
        n = len(shown)
        right = _normalised(belief) @ closest_fraction(values, shown)[:, answer.choice]
        wrong = (1.0 - right) / (n - 1)
        eps = self.eps_a / (self.eps_a + self.eps_b)
        denom = eps * wrong + (1.0 - eps) * right
        r = float(eps * wrong / denom) if denom > 0 else eps
        self.eps_a += r
        self.eps_b += 1.0 - r
