import numpy as np
import pytest
import torch

from core.sysid.models import HIDDEN, OSIModel, SIModel, anchored_estimate, mlp_trunk
from core.tasks.candidates import CandidateSet, cube_masses, desk_heights


def test_trunk_has_the_paper_widths_and_tanh() -> None:
    trunk = mlp_trunk(9)
    linears = [m for m in trunk if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == list(HIDDEN)
    assert sum(isinstance(m, torch.nn.Tanh) for m in trunk) == len(HIDDEN)


def test_si_outputs_a_distribution_per_slice() -> None:
    torch.manual_seed(0)
    model = SIModel(5, 11)
    dist = model(np.zeros((3, 5)))
    assert dist.shape == (3, 11)
    assert torch.allclose(dist.sum(dim=1), torch.ones(3))
    assert model.session_distribution(np.zeros((4, 5))).shape == (1, 11)


def test_bad_slice_shape_names_the_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(B >= 1, 5\), got shape \(3, 4\)"):
        SIModel(5, 11)(np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"got shape \(5,\)"):
        OSIModel(5)(np.zeros(5))


def test_estimate_needs_the_matching_candidate_set() -> None:
    model = SIModel(2, 11)
    assert desk_heights().values[0] <= model.estimate(np.zeros((2, 2)), desk_heights()) <= 0.86
    with pytest.raises(ValueError, match="11 candidates"):
        model.estimate(np.zeros((2, 2)), cube_masses())


def test_normaliser_centres_and_leaves_constant_features_unscaled() -> None:
    model = SIModel(2, 3)
    x = np.array([[1.0, 5.0], [3.0, 5.0]])
    model.fit_normaliser(x)
    assert model.x_mean.tolist() == [2.0, 5.0] and model.x_std.tolist() == [1.0, 1.0]


@pytest.mark.parametrize("cls", [SIModel, OSIModel])
def test_checkpoint_round_trip_reproduces_outputs(cls: type[SIModel] | type[OSIModel]) -> None:
    torch.manual_seed(1)
    model: SIModel | OSIModel = SIModel(4, 6, (16, 8)) if cls is SIModel else OSIModel(4, (16, 8))
    x = np.random.default_rng(0).normal(size=(5, 4))
    model.fit_normaliser(x + 3.0)
    if isinstance(model, OSIModel):
        model.fit_target_normaliser(np.array([0.2, 0.4, 0.9]))
    ckpt = model.to_checkpoint()
    again = cls.from_checkpoint(ckpt)
    assert again.config() == model.config()
    assert torch.equal(again(x), model(x))


def test_checkpoint_kind_is_checked() -> None:
    with pytest.raises(ValueError, match="'osi', expected 'si'"):
        SIModel.from_checkpoint(OSIModel(3).to_checkpoint())


def test_log_linear_pooling_is_the_normalised_geometric_mean_of_the_slices() -> None:
    torch.manual_seed(0)
    model = SIModel(3, 4)
    x = torch.randn(6, 3)
    d = model(x).double()
    geo = torch.exp(torch.log(d).mean(dim=0))
    pooled = model.session_distribution(x, "log_linear")[0].double()
    assert torch.allclose(pooled, geo / geo.sum(), atol=1e-6)
    assert torch.allclose(model.session_distribution(x)[0].double(), d.mean(dim=0), atol=1e-6)
    # One slice: both pools are that slice's distribution.
    one = x[:1]
    assert torch.allclose(model.session_distribution(one, "log_linear"), model(one), atol=1e-6)


def test_log_linear_pooling_lets_agreeing_slices_outvote_one_outlier() -> None:
    """Nine slices that put 0.6 on candidate 0 and one that puts 0.97 on candidate 2: the
    average gives the outlier's candidate more mass than the geometric mean does."""
    model = SIModel(1, 3)  # its logits are replaced by the slices' below
    typical = np.log([0.6, 0.3, 0.1])
    outlier = np.log([0.01, 0.02, 0.97])
    logits = torch.tensor(np.stack([typical] * 9 + [outlier]), dtype=torch.float32)
    model.logits = lambda x: logits  # type: ignore[method-assign]
    c = CandidateSet(np.array([0.1, 0.5, 0.9]), "cube mass", "kg")
    x = np.zeros((10, 1))
    mean_pool = model.session_distribution(x)[0]
    geo_pool = model.session_distribution(x, "log_linear")[0]
    assert float(geo_pool[2]) < float(mean_pool[2])
    assert model.mode(x, c, "log_linear") == 0.1
    assert model.estimate(x, c, "log_linear") < model.estimate(x, c, "mean")
    # The read-out every figure and the server use is the log-linear pool.
    assert model.estimate(x, c) == model.estimate(x, c, "log_linear")


def test_osi_median_read_out_ignores_one_outlying_slice() -> None:
    model = OSIModel(1)
    per_slice = torch.tensor([0.3] * 9 + [5.0])
    model.forward = lambda x: per_slice  # type: ignore[method-assign]
    x = np.zeros((10, 1))
    assert model.estimate(x) == pytest.approx(0.3)
    assert model.estimate(x, "mean") == pytest.approx(0.77)
    with pytest.raises(ValueError, match="OSI pooling must be"):
        model.estimate(x, "mode")  # type: ignore[arg-type]


def test_unknown_pooling_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="pooling must be"):
        SIModel(2, 3).session_distribution(np.zeros((2, 2)), "median")  # type: ignore[arg-type]


def _sure(c: CandidateSet, value: float) -> np.ndarray:
    return np.eye(len(c))[c.index_of(value)]


def test_anchored_estimate_keeps_a_pinned_anchor_its_cell_agrees_with() -> None:
    """A prior that is exactly its anchor's interpolation (σ = 0) keeps its anchor where
    the belief's cell holds it, and gives way to the candidate where it does not."""
    c = desk_heights()
    prior = 0.7 * _sure(c, 0.79) + 0.3 * _sure(c, 0.80)  # anchor 0.793, nothing spread
    assert anchored_estimate(prior, _sure(c, 0.79), c) == pytest.approx(0.793, abs=1e-4)
    assert anchored_estimate(prior, _sure(c, 0.81), c) == pytest.approx(0.81)
    assert anchored_estimate(prior, _sure(c, 0.77), c) == pytest.approx(0.77)
    assert 0.79 < anchored_estimate(prior, prior, c) < 0.80  # step 0: near the anchor


def test_anchored_estimate_moves_a_near_anchor_to_the_cells_edge() -> None:
    """A sure, slightly spread prior just past the preferred cell lands by its edge: the
    estimate is closer to any φ in the cell than the cell's candidate is to its edge."""
    c = desk_heights()
    prior = 0.05 * _sure(c, 0.79) + 0.75 * _sure(c, 0.80) + 0.2 * _sure(c, 0.81)  # 0.8015
    est = anchored_estimate(prior, _sure(c, 0.79), c)
    lo, hi = c.cell(0.79)
    assert lo < est < hi and est > 0.79 + 0.002, est


def test_anchored_estimate_follows_the_preferences_where_the_physics_is_vague() -> None:
    """A flat prior (anchor 0.81, spread over all of Φ) hands the estimate to the belief:
    a sure belief gives its candidate, a split one the split's mean."""
    c = desk_heights()
    flat = np.full(len(c), 1 / len(c))
    assert anchored_estimate(flat, _sure(c, 0.78), c) == pytest.approx(0.78, abs=5e-4)
    split = 0.5 * _sure(c, 0.78) + 0.5 * _sure(c, 0.84)
    assert anchored_estimate(flat, split, c) == pytest.approx(0.81, abs=3e-4)
    assert anchored_estimate(flat, flat, c) == pytest.approx(0.81, abs=1e-9)
    with pytest.raises(ValueError, match=r"\(10,\).*\(11,\)"):
        anchored_estimate(flat, np.ones(10) / 10, c)
