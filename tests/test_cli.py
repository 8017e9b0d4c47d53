"""The command line reports bad input as a clear message and exit status 2."""

from __future__ import annotations

import pytest

from coachlab import bench_cli
from coachlab.cli import main


def test_unknown_figure_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "fig9", "--out", "x"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_missing_out_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["bench", "sim"])
    assert "--out" in capsys.readouterr().err


def test_bench_outside_a_checkout_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(bench_cli, "checkout_root", lambda: None)
    assert main(["bench", "sim", "--out", "x.json"]) == 2
    assert capsys.readouterr().err.strip() == bench_cli.NO_CHECKOUT
