"""The server proposes preference queries with core's `select_query`, as the experiments do."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch

from core.humans.base import PreferenceAnswer
from core.sysid.config import Sampling
from core.sysid.models import READOUT, SIModel, anchored_estimate
from core.sysid.queries import AnswerModelFit, select_query
from core.tasks.candidates import CandidateSet
from server.schemas import StudyConfig
from server.services import sysid_updates
from server.services.blobs import npy_bytes


@pytest.mark.parametrize("sampling", ["uniform", "belief", "infogain"])
@pytest.mark.parametrize("n_way", [2, 3])
def test_server_asks_what_core_asks(
    monkeypatch: pytest.MonkeyPatch, sampling: Sampling, n_way: int
) -> None:
    cfg = StudyConfig(task="wipe", mode="preference", sampling=sampling, n_way=n_way)
    values = sysid_updates.candidate_values(cfg)
    belief = np.exp(-0.5 * ((np.arange(len(values)) - 6.3) / 1.2) ** 2)
    belief /= belief.sum()
    fit = AnswerModelFit()
    fit.update(belief, values, [5, 7], PreferenceAnswer.choose(0))
    fit.update(belief, values, [5, 7], PreferenceAnswer.tie())
    calls: list[Any] = []

    def fake_fit(db: Any, session: Any, vals: list[float]) -> AnswerModelFit:
        calls.append(vals)
        return fit

    monkeypatch.setattr(sysid_updates, "_answer_fit", fake_fit)
    mv = SimpleNamespace(params={"belief": belief.tolist()})
    got = sysid_updates._shown(None, None, cfg, mv, np.random.default_rng([3, 13, 0]))  # type: ignore[arg-type]
    want = select_query(
        belief,
        values,
        n_way,
        sampling,
        np.random.default_rng([3, 13, 0]),
        fit.model(),
    )
    assert got == want and len(set(got)) == n_way
    assert len(calls) == (sampling == "infogain")


def test_a_versions_estimate_is_the_anchored_read_out_and_its_belief_the_mean_pool() -> None:
    """The estimate the dashboard shows is read as every figure reads it: the read-out
    (`READOUT`) anchored on the first version's (`anchored_estimate`); the stored belief,
    which the next query is chosen from, is Alg 2's mean pool."""
    torch.manual_seed(4)
    cfg = StudyConfig(task="wipe", mode="preference")
    values = sysid_updates.candidate_values(cfg)
    model = SIModel(3, len(values))
    with torch.no_grad():  # confident slices that disagree, so the two pools differ
        model.head.weight.mul_(30.0)
    probe = np.random.default_rng(4).normal(size=(40, 3)) * 3.0
    study = SimpleNamespace(config=cfg.model_dump())
    session = SimpleNamespace(probe_slices=npy_bytes(probe), study=study)
    est, belief, prior = sysid_updates._estimate(model, session, None)  # type: ignore[arg-type]
    c = CandidateSet(np.array(values), name="phi", units="")
    readout = model.readout(probe, c, READOUT)
    assert np.allclose(prior, readout)  # a first version is its own anchor
    assert est == pytest.approx(anchored_estimate(readout, readout, c))
    assert est != pytest.approx(model.estimate(probe, c, "mean"), abs=1e-4)
    mean_pool = model.session_distribution(probe)[0].detach().double().numpy()
    assert np.allclose(belief, mean_pool)
    # A later version keeps the first one's prior and is anchored on it.
    flat = [1 / len(values)] * len(values)
    est2, _, prior2 = sysid_updates._estimate(model, session, flat)  # type: ignore[arg-type]
    assert prior2 == pytest.approx(flat)
    assert est2 == pytest.approx(anchored_estimate(np.array(flat), readout, c))
