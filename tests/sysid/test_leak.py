"""The leak test: nothing SI sees before contact carries φ (and the test can tell a leak)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from core.envs import WipeEnv
from core.policy.controller import ExpertController
from core.sysid.leak import leak_test

WORLDS = 40
"""Training and held-out worlds each (seed 1 here; the reported run uses 100 + 100)."""


@pytest.mark.parametrize("task", ["wipe", "push"])
def test_nothing_before_contact_beats_the_prior(task: str) -> None:
    report = leak_test(task, ExpertController(), WORLDS, WORLDS, seed=1, ticks=12)
    assert report.pre_contact_ticks >= 1
    # Sampling noise of a ridge fit on 40 worlds is ~10 % of the prior's error.
    assert report.first_slice_mae > 0.85 * report.prior_mae, report
    assert report.worst_ratio() > 0.85, report


def test_the_old_reset_leaks_the_desk_height(monkeypatch: pytest.MonkeyPatch) -> None:
    """Positive control: settling the tool 5 mm above the true desk (the earlier reset)
    hands the desk height to the first slice, and the test says so."""
    settle = WipeEnv.reset

    def leaky_reset(self: WipeEnv, **kwargs: Any) -> Any:
        settle(self, **kwargs)
        start = self.scene.tool_pos
        self.stack.settle_to(np.array([start[0], start[1], self.scene.desk_height + 0.005]))
        return self._obs(), self._info(np.zeros(1))

    monkeypatch.setattr(WipeEnv, "reset", leaky_reset)
    report = leak_test("wipe", ExpertController(), WORLDS, WORLDS, seed=1, ticks=6)
    assert report.first_slice_mae < 0.2 * report.prior_mae, report
