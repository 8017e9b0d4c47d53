import copy

import numpy as np
import pytest
import torch

from core.clips import run_preference_clip
from core.humans.base import PreferenceAnswer
from core.humans.outcomes import ClipOutcome
from core.humans.preference import ScriptedPreferenceTeacher
from core.policy.controller import ExpertController
from core.sysid.finetune import (
    FinetuneConfig,
    PreferenceSession,
    apply_preference,
    apply_preferred_candidate,
)
from core.sysid.models import SIModel
from core.sysid.slices import make_slices, rollout_slices, slice_dim
from core.tasks import candidates_for, make_env


def model() -> SIModel:
    torch.manual_seed(0)
    return SIModel(4, 5, hidden=(8,))


X = np.random.default_rng(0).normal(size=(6, 4))


def test_preference_naming_a_clip_not_shown_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"clip 2.*only 2 clips.*\[0, 3\]"):
        apply_preference(model(), X, [0, 3], PreferenceAnswer.choose(2))
    with pytest.raises(ValueError, match=r"candidate 4 was not shown \(shown=\[0, 3\]\)"):
        apply_preferred_candidate(model(), X, [0, 3], 4)


def test_bad_p_and_too_few_candidates_name_the_values() -> None:
    with pytest.raises(ValueError, match=r"1\.5"):
        apply_preference(model(), X, [0, 3], PreferenceAnswer.choose(0), p=1.5)
    with pytest.raises(ValueError, match=r"N >= 2.*\[1\]"):
        apply_preference(model(), X, [1], PreferenceAnswer.choose(0))
    with pytest.raises(ValueError, match="num_shown=1"):
        FinetuneConfig(num_shown=1)
    with pytest.raises(ValueError, match=r"-0\.1"):
        FinetuneConfig(p=-0.1)


def test_tie_and_cant_tell_leave_the_model_unchanged() -> None:
    m = model()
    before = copy.deepcopy(m.state_dict())
    assert apply_preference(m, X, [0, 1], PreferenceAnswer.tie()) is None
    assert apply_preference(m, X, [0, 1], PreferenceAnswer.cant_tell()) is None
    for k, v in m.state_dict().items():
        assert torch.equal(v, before[k])


@pytest.mark.parametrize("loss", ["soft", "ce"])
def test_a_preference_moves_belief_toward_the_chosen(loss: str) -> None:
    m = model()
    d0 = m.session_distribution(X)[0].detach()
    apply_preference(m, X, [1, 3], PreferenceAnswer.choose(1), loss=loss, lr=0.5)  # type: ignore[arg-type]
    d1 = m.session_distribution(X)[0].detach()
    assert d1[3] > d0[3] and d1[1] < d0[1]


def test_make_slices_shape_and_check() -> None:
    s = make_slices(np.zeros((5, 9)), np.ones((5, 3)))
    assert s.shape == (3, 36)
    with pytest.raises(ValueError, match=r"\(5, 9\).*\(4, 3\)"):
        make_slices(np.zeros((5, 9)), np.ones((4, 3)))


def test_wipe_clip_scores_peak_at_the_true_height() -> None:
    env = make_env("wipe")
    c = candidates_for("wipe")
    runs = [
        run_preference_clip(env, ExpertController(), 0.80, float(v), seed=1, max_ticks=30)
        for v in c.values
    ]
    scores = [r.outcome.score for r in runs]
    assert int(np.argmax(scores)) == c.index_of(0.80)
    assert scores[c.index_of(0.79)] > scores[c.index_of(0.77)]


def test_force_deviation_breaks_in_band_ties() -> None:
    near = ClipOutcome("wipe", contact_in_band_fraction=1.0, force_deviation=0.1)
    far = ClipOutcome("wipe", contact_in_band_fraction=1.0, force_deviation=0.5)
    assert near.score > far.score
    with pytest.raises(ValueError, match="force_deviation"):
        ClipOutcome("push", final_distance=0.1, force_deviation=0.1)


def test_session_with_a_perfect_teacher_improves_a_wrong_belief() -> None:
    env = make_env("wipe")
    c = candidates_for("wipe")
    m = SIModel(slice_dim("wipe"), len(c), hidden=(16,))
    slices = rollout_slices(env, ExpertController(), 0.84, 0.81, seed=0)
    session = PreferenceSession(
        m, c, env, ExpertController(), 0.84, slices, FinetuneConfig(lr=1.0, sampling="belief")
    )
    first = abs(session.estimate() - 0.84)
    rng = np.random.default_rng(0)
    for _ in range(10):
        session.step(ScriptedPreferenceTeacher(0.0), rng)
    assert abs(session.estimate() - 0.84) < first
    assert len(session.history) == 10


def test_max_grad_norm_bounds_one_answers_step() -> None:
    """Rejecting a candidate SI finds improbable has an Eq 2 gradient ∝ p / D: clipped,
    one answer moves the weights by at most lr · max_grad_norm."""
    lr, bound = 0.5, 0.01

    def step(max_grad_norm: float | None) -> float:
        m = model()
        before = torch.cat([p.detach().flatten().clone() for p in m.parameters()])
        apply_preference(
            m, X, [1, 3], PreferenceAnswer.choose(1), lr=lr, max_grad_norm=max_grad_norm
        )
        after = torch.cat([p.detach().flatten() for p in m.parameters()])
        return float((after - before).norm())

    free, clipped = step(None), step(bound)
    assert free > lr * bound * 1.5  # the bound is active on this input
    assert clipped == pytest.approx(lr * bound, rel=1e-3)
    with pytest.raises(ValueError, match=r"max_grad_norm.*-1"):
        FinetuneConfig(max_grad_norm=-1.0)
    with pytest.raises(ValueError, match=r"max_grad_norm.*0\.0"):
        apply_preference(model(), X, [1, 3], PreferenceAnswer.choose(1), max_grad_norm=0.0)


def test_the_output_bias_takes_its_own_step() -> None:
    """`bias_lr` scales the output bias's step alone; the other weights move as with `lr`."""

    def deltas(bias_lr: float | None) -> tuple[torch.Tensor, torch.Tensor]:
        m = model()
        b0 = m.head.bias.detach().clone()
        w0 = torch.cat(
            [q.detach().flatten().clone() for n, q in m.named_parameters() if n != "head.bias"]
        )
        apply_preference(m, X, [1, 3], PreferenceAnswer.choose(1), lr=0.01, bias_lr=bias_lr)
        w1 = torch.cat([q.detach().flatten() for n, q in m.named_parameters() if n != "head.bias"])
        return m.head.bias.detach() - b0, w1 - w0

    (db_plain, dw_plain), (db_own, dw_own) = deltas(None), deltas(1.0)
    assert float(db_plain.abs().max()) > 0
    assert torch.allclose(dw_own, dw_plain)
    assert torch.allclose(db_own, 100 * db_plain, rtol=1e-3, atol=1e-6)
    with pytest.raises(ValueError, match=r"bias_lr.*-1"):
        FinetuneConfig(bias_lr=-1.0)


def test_a_bias_step_shifts_the_belief_alike_on_slices_it_never_saw() -> None:
    """What the output bias learns from one world's slices carries to fresh ones: the
    log-linear read of any slices moves by the same log-offset per candidate."""
    fresh = np.random.default_rng(1).normal(size=(9, 4))
    c = candidates_for("wipe")
    torch.manual_seed(0)
    m5 = SIModel(4, len(c), hidden=(8,))
    before = np.log(m5.readout(fresh, c))
    b0 = m5.head.bias.detach().clone()
    apply_preference(m5, X, [1, 3], PreferenceAnswer.choose(1), lr=1e-12, bias_lr=1.0)
    shift = (m5.head.bias.detach() - b0).double().numpy()
    after = np.log(m5.readout(fresh, c))
    moved = after - before
    assert np.abs(shift).max() > 1e-3
    np.testing.assert_allclose(moved - moved.mean(), shift - shift.mean(), atol=1e-5)


def _bimodal_model() -> tuple[SIModel, torch.Tensor]:
    """A small SI whose belief over the cube masses peaks at 0.5 and 0.9 kg."""
    from core.sysid.training import PretrainConfig, pretrain_si

    torch.manual_seed(0)
    x = torch.randn(64, 6)
    target = np.full(10, 0.02)
    target[4], target[8] = 0.45, 0.39  # 0.5 kg and 0.9 kg
    si = SIModel(6, 10)
    pretrain_si(si, x, np.tile(target / target.sum(), (64, 1)), PretrainConfig(epochs=300))
    return si, x


@pytest.mark.parametrize("over_shown", [False, True])
def test_bimodal_belief_and_a_perfect_teacher(over_shown: bool) -> None:
    """Truth 0.5 kg, asked 0.6 vs 0.9 again and again; the teacher picks 0.6 each time.

    Over all of Φ (the literal reading) Eq 2 keeps the rejected 0.9 (its weight
    D - p is positive) and drains the unshown truth: the estimate moves away from it.
    Conditioned on the shown pair the truth keeps its mass and the estimate improves.
    """
    from core.humans.base import QueryTruth
    from core.humans.preference import ClosestCandidateTeacher

    si, x = _bimodal_model()
    c = candidates_for("push")
    with torch.no_grad():
        start = si.session_distribution(x)[0].numpy()
    assert start[4] > 0.3 and start[8] > 0.3
    est0 = si.estimate(x, c)
    teacher, rng = ClosestCandidateTeacher(), np.random.default_rng(0)
    for _ in range(10):
        answer = teacher.prefer([], rng, QueryTruth((0.6, 0.9), 0.5))
        apply_preference(si, x, [5, 8], answer, lr=0.05, max_grad_norm=1.0, over_shown=over_shown)
    with torch.no_grad():
        end = si.session_distribution(x)[0].numpy()
    est1 = si.estimate(x, c)
    if over_shown:
        assert abs(est1 - 0.5) < abs(est0 - 0.5) - 0.05
        assert end[8] < 0.5 * start[8]
        assert end[4] > start[4]
    else:  # the divergence the conditioned update fixes (0.658 -> 0.699 kg here)
        assert abs(est1 - 0.5) > abs(est0 - 0.5) + 0.02
        assert end[4] < 0.5 * start[4]
        assert end[8] > start[8]
