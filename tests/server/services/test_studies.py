"""A study's defaults are core's frozen configs', except where the server says why not."""

from __future__ import annotations

from core.planner.abstract_env import AbstractEnvConfig
from core.planner.coach import DEFAULT_ONLINE_VARIANT, CoachConfig
from core.planner.grid import GridSpec, GridWorld
from core.sysid.finetune import FinetuneConfig
from server.schemas import StudyConfig
from server.services.studies import desk_height, episode_steps


def test_study_defaults_are_cores() -> None:
    cfg = StudyConfig(task="wipe")
    grid, coach, si = AbstractEnvConfig(), CoachConfig(), FinetuneConfig()
    assert (cfg.grid_rows, cfg.grid_cols, cfg.episode_steps) == (
        grid.rows,
        grid.cols,
        grid.max_steps,
    )
    # COACH: core's pick of variant, with that variant's α (null here) and core's λ.
    assert (cfg.coach_variant, cfg.coach_alpha) == (DEFAULT_ONLINE_VARIANT, None)
    assert cfg.coach_trace_decay == coach.trace_decay
    assert (
        cfg.n_way,
        cfg.p,
        cfg.loss,
        cfg.si_lr,
        cfg.si_bias_lr,
        cfg.si_max_grad_norm,
        cfg.clip_ticks,
    ) == (
        si.num_shown,
        si.p,
        si.loss,
        si.lr,
        si.bias_lr,
        si.max_grad_norm,
        si.clip_ticks,
    )
    assert cfg.sampling == "infogain" and si.sampling == "uniform"  # the one deliberate change


def test_episode_length_and_desk_fall_back_to_cores() -> None:
    cfg = StudyConfig(task="wipe", grid_rows=3, grid_cols=5)
    assert episode_steps(cfg) == GridWorld(GridSpec.for_desk(3, 5)).max_steps == 45
    assert episode_steps(cfg.model_copy(update={"episode_steps": 7})) == 7
    assert desk_height(None) == AbstractEnvConfig().desk_height
    assert desk_height(0.78) == 0.78
