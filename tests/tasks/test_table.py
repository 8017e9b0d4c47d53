"""The task table: one spec per task, looked up by name, with the clip rules people see."""

from __future__ import annotations

import numpy as np
import pytest

from core.envs import PushEnv, WipeEnv
from core.tasks import TASKS, candidates_for, make_env, phi_range, task_spec
from core.tasks.push import PUSH_REST_TICKS, PushClipMeter
from core.tasks.wipe import WipeClipMeter, nominal_press_force
from core.types import TASK_NAMES


def test_every_task_has_one_spec_named_for_it() -> None:
    assert tuple(TASKS) == TASK_NAMES
    for name, spec in TASKS.items():
        assert spec.name == name and task_spec(name) is spec


def test_an_unknown_task_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"'sweep'.*\['wipe', 'push'\]"):
        task_spec("sweep")


def test_envs_and_candidates_come_from_the_table() -> None:
    assert isinstance(make_env("wipe"), WipeEnv) and isinstance(make_env("push"), PushEnv)
    assert phi_range("wipe") == (0.76, 0.86)
    assert len(candidates_for("push")) == 10
    # reset options name the env's own φ option and keep the others
    assert task_spec("push").reset_options(0.3, start=(0.5, 0.0)) == {
        "start": (0.5, 0.0),
        "cube_mass": 0.3,
    }


def test_phi_checks_are_the_scene_ranges() -> None:
    with pytest.raises(ValueError, match="desk_height"):
        task_spec("wipe").check_phi(2.0)
    with pytest.raises(ValueError, match="cube_mass"):
        task_spec("push").check_phi(0.0)


def test_wipe_meter_averages_band_over_ticks_and_press_over_contact() -> None:
    env = make_env("wipe")
    nominal = nominal_press_force(env)
    assert nominal is not None
    assert nominal == pytest.approx(8.3)  # the calibrated mark (core/tasks/wipe.py)
    meter = WipeClipMeter(env)
    # Three ticks: descending (no contact), fully in band at the nominal force, then half
    # in band at 1.5 x nominal. The press deviation is read over the two contact ticks.
    assert not meter.tick(env, {"in_band_fraction": 0.0, "contact_force": 0.0})
    assert not meter.tick(env, {"in_band_fraction": 1.0, "contact_force": nominal})
    assert not meter.tick(env, {"in_band_fraction": 0.5, "contact_force": 1.5 * nominal})
    o = meter.outcome()
    assert o.contact_in_band_fraction == pytest.approx(0.5)
    assert o.force_deviation == pytest.approx((0.0 + 0.5) / 2)
    assert o.frame_scores == pytest.approx((0.0, 1 / 3, 1 / 6))
    # A clip that never touches the desk reads as fully off the mark.
    idle = WipeClipMeter(env)
    idle.tick(env, {"in_band_fraction": 0.0, "contact_force": 0.0})
    assert idle.outcome().force_deviation == 1.0


def test_push_meter_ends_once_the_pushed_cube_and_the_tool_rest() -> None:
    env = make_env("push")
    env.reset(seed=0)
    meter = PushClipMeter(env)
    info = {"cube_distance": 0.1}
    # Nothing has moved: standing still before a push never ends the clip.
    assert not any(meter.tick(env, info) for _ in range(3 * PUSH_REST_TICKS))
    cube = env.scene.cube_pos.copy()
    env.scene.set_cube_xy(cube[:2] + np.array([0.02, 0.0]))  # the cube was pushed 2 cm
    ended = [meter.tick(env, info) for _ in range(PUSH_REST_TICKS + 1)]
    assert ended[-1] and not any(ended[:-1])  # ...then rested for PUSH_REST_TICKS ticks
    assert meter.outcome().final_distance == pytest.approx(0.1)


def test_an_empty_clip_has_no_outcome() -> None:
    with pytest.raises(ValueError, match="at least one tick"):
        WipeClipMeter(make_env("wipe")).outcome()
