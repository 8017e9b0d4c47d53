import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from core import pretrain_cli
from core.policy.learned import load_controller
from core.sysid.checkpoints import load_osi, load_si
from core.sysid.slices import rollout_slices
from core.tasks import candidates_for, make_env


def test_cli_registers_the_flags() -> None:
    parser = argparse.ArgumentParser()
    pretrain_cli.register(parser.add_subparsers())
    args = parser.parse_args(
        ["pretrain", "--task", "push", "--quick", "--models-dir", "m", "--seed", "3"]
    )
    assert (args.task, args.quick, args.models_dir, args.seed) == ("push", True, Path("m"), 3)
    with pytest.raises(SystemExit):
        parser.parse_args(["pretrain", "--task", "lift"])


@pytest.mark.slow
def test_quick_pretrain_writes_loadable_checkpoints(tmp_path: Path) -> None:
    meta = pretrain_cli.pretrain_task("wipe", tmp_path, quick=True, seed=0, progress=False)
    on_disk = json.loads((tmp_path / "wipe_meta.json").read_text())
    assert on_disk["code_version"] and on_disk["sysid"]["slices"] > 0
    assert meta["sysid"]["heldout"]["si_mae"] < meta["sysid"]["heldout"]["prior_mae"]
    controller = load_controller("wipe", tmp_path)
    si, osi = load_si("wipe", tmp_path), load_osi("wipe", tmp_path)
    env = make_env("wipe")
    slices = rollout_slices(env, controller, 0.8, 0.81, seed=0)
    c = candidates_for("wipe")
    assert c.values[0] <= si.estimate(slices, c) <= c.values[-1]
    assert np.isfinite(osi.estimate(slices))
    with pytest.raises(FileNotFoundError, match="coachlab pretrain --task push"):
        load_si("push", tmp_path)
