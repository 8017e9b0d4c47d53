"""The `sysid` section's rule for reaching the floor. The section itself, in quick mode,
is checked on the quick run of `coachlab experiment efficiency` that writes it
(tests/experiments/test_efficiency.py): running it twice cost the suite three minutes."""

from __future__ import annotations

from core.experiments.efficiency_sysid import first_within


def test_first_within() -> None:
    assert first_within([5.0, 3.0, 1.2, 2.0, 1.0], 1.0, 0.5) == 2
    assert first_within([5.0, 3.0, 1.2, 2.0, 1.0], 1.0, 0.5, stays=True) == 4
    assert first_within([5.0, 3.0], 1.0, 0.5) is None
