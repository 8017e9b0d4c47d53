import numpy as np
import pytest
import torch

from core.sysid.models import OSIModel, SIModel
from core.sysid.training import (
    FinetuneLoss,
    PretrainConfig,
    finetune_step,
    pretrain_osi,
    pretrain_si,
)
from core.tasks.candidates import desk_heights
from tests.sysid.data import Data

CFG = PretrainConfig(epochs=25, batch_size=64, lr=3e-3)


def middle_guess_error(phi: np.ndarray) -> float:
    return float(np.abs(phi - desk_heights().values[5]).mean())


def test_si_pretraining_beats_guessing_the_middle(synthetic_slices: Data) -> None:
    x, index, phis = synthetic_slices
    train, test = slice(0, 600), slice(600, None)
    torch.manual_seed(0)
    model = SIModel(x.shape[1], len(phis))
    losses = pretrain_si(model, x[train], index[train], CFG, np.random.default_rng(0))
    assert len(losses) == CFG.epochs and losses[-1] < losses[0]
    errors = [
        abs(model.estimate(xi[None], phis) - phis.values[i])
        for xi, i in zip(x[test], index[test], strict=True)
    ]
    assert np.mean(errors) < 0.5 * middle_guess_error(phis.values[index[test]])


def test_osi_pretraining_beats_guessing_the_middle(synthetic_slices: Data) -> None:
    x, index, phis = synthetic_slices
    phi = phis.values[index]
    torch.manual_seed(0)
    model = OSIModel(x.shape[1])
    losses = pretrain_osi(model, x[:600], phi[:600], CFG, np.random.default_rng(0))
    assert losses[-1] < losses[0]
    errors = np.abs(model(x[600:]).detach().numpy() - phi[600:])
    assert errors.mean() < 0.5 * middle_guess_error(phi[600:])
    per_slice = model(x[600:]).detach()
    assert model.estimate(x[600:], "mean") == pytest.approx(float(per_slice.mean()))
    assert model.estimate(x[600:]) == pytest.approx(float(per_slice.median()))  # OSI_READOUT


def test_pretraining_is_reproducible_from_the_rng(synthetic_slices: Data) -> None:
    x, index, phis = synthetic_slices
    cfg = PretrainConfig(epochs=2, batch_size=50)
    runs = []
    for _ in range(2):
        torch.manual_seed(0)
        runs.append(
            pretrain_si(
                SIModel(x.shape[1], len(phis), (8,)), x, index, cfg, np.random.default_rng(3)
            )
        )
    assert runs[0] == runs[1]


def test_pretraining_validates_its_inputs(synthetic_slices: Data) -> None:
    x, index, phis = synthetic_slices
    with pytest.raises(ValueError, match=r"\(660, 5\) and \(659,\)"):
        pretrain_si(SIModel(5, len(phis)), x, index[1:], CFG)
    with pytest.raises(ValueError, match=r"\[0, 11\)"):
        pretrain_si(SIModel(5, len(phis)), x, index + 1, CFG)
    with pytest.raises(ValueError, match="epochs"):
        PretrainConfig(epochs=0)


@pytest.mark.parametrize(
    ("loss", "shown"), [("soft", [0, 10]), ("ce", [0, 10]), ("soft", [0, 5, 10])]
)
def test_finetune_moves_the_estimate_toward_the_preferred_candidate(
    loss: FinetuneLoss, shown: list[int]
) -> None:
    phis = desk_heights()
    torch.manual_seed(0)
    model = SIModel(3, len(phis))
    x = np.random.default_rng(0).normal(size=(4, 3))
    before = model.estimate(x, phis)
    d_before = model.session_distribution(x).detach()[0]
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    values = [finetune_step(model, opt, x, shown, len(shown) - 1, loss) for _ in range(10)]
    assert all(np.isfinite(values))
    d_after = model.session_distribution(x).detach()[0]
    assert d_after[shown[-1]] > d_before[shown[-1]] and d_after[shown[0]] < d_before[shown[0]]
    assert model.estimate(x, phis) > before + 0.01


def test_finetune_validates_the_preference() -> None:
    model = SIModel(3, 4)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    x = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"\[1\]"):
        finetune_step(model, opt, x, [1], 0)
    with pytest.raises(ValueError, match=r"shown \[1, 2\], got 2"):
        finetune_step(model, opt, x, [1, 2], 2)
    with pytest.raises(ValueError, match="'mse'"):
        finetune_step(model, opt, x, [1, 2], 0, loss="mse")  # type: ignore[arg-type]
