"""The study's exclusion rules on a catch record."""

from __future__ import annotations

from server.schemas import QualityConfig, StudyConfig
from server.services.reliability import rule_broken


def _cfg(**rules: object) -> StudyConfig:
    return StudyConfig(task="wipe", quality=QualityConfig.model_validate(rules))


def test_max_failed_catches() -> None:
    cfg = _cfg(max_failed_catches=2)
    assert rule_broken(cfg, passed=9, failed=1) is None
    assert rule_broken(cfg, passed=9, failed=2) == (
        "2 failed catch queries (the study screens out at 2)"
    )


def test_min_catch_accuracy_waits_for_enough_catches() -> None:
    cfg = _cfg(min_catch_accuracy=0.75, min_catches=4)
    assert rule_broken(cfg, passed=1, failed=2) is None  # 3 catches: too few to judge
    assert rule_broken(cfg, passed=3, failed=1) is None  # 75 %: not below
    reason = rule_broken(cfg, passed=2, failed=2)
    assert reason is not None and "2/4" in reason and "75%" in reason


def test_no_rules_screen_nobody() -> None:
    assert rule_broken(_cfg(), passed=0, failed=50) is None
