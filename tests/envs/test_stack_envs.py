"""The Gymnasium environments: registration, the env checker, seeding, expert P."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import core.envs  # noqa: F401  (registers the ids)
from core.envs import WIPE_GOAL_TOLERANCE, PushEnv, WipeEnv


@pytest.mark.parametrize("env_id", ["CoachLab/Wipe-v0", "CoachLab/Push-v0"])
def test_check_env_passes(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_cls", [WipeEnv, PushEnv])
def test_seeded_resets_are_reproducible(env_cls: type[WipeEnv] | type[PushEnv]) -> None:
    env = env_cls()
    obs_a, _ = env.reset(seed=7)
    traj_a = [env.step(env.expert_action())[0] for _ in range(5)]
    obs_b, _ = env.reset(seed=7)
    traj_b = [env.step(env.expert_action())[0] for _ in range(5)]
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(np.array(traj_a), np.array(traj_b))
    obs_c, _ = env.reset(seed=8)
    assert not np.array_equal(obs_a, obs_c)


def test_observation_carries_joint_state_pose_and_force() -> None:
    env = WipeEnv()
    obs, info = env.reset(seed=0, options={"desk_height": 0.78, "goal": (0.6, 0.1)})
    np.testing.assert_allclose(obs[WipeEnv.OBS["q"]], env.scene.q)
    np.testing.assert_allclose(obs[WipeEnv.OBS["tool_pos"]], env.scene.tool_pos)
    np.testing.assert_allclose(obs[WipeEnv.OBS["goal"]], (0.6, 0.1))
    assert info["desk_height"] == pytest.approx(0.78)
    for _ in range(40):  # from the 0.87 m approach height down to 0.78 m, then pressing
        obs, _, _, _, info = env.step(env.expert_action())
    # Pressing: the measured z force in the observation agrees with the contact force.
    assert obs[WipeEnv.OBS["force"]][2] == pytest.approx(info["contact_force"], rel=0.2, abs=1)
    assert info["contact_force"] > 1.0


@pytest.mark.parametrize("seed", range(4))
def test_wipe_expert_reaches_goal_in_the_safe_band(seed: int) -> None:
    env = WipeEnv()
    env.reset(seed=seed, options={"desk_height": float(np.linspace(0.76, 0.86, 4)[seed])})
    bands, contacts = [], []
    for _ in range(env.max_steps):  # the whole episode: a near goal is reached mid-descent
        _, _, _, _, info = env.step(env.expert_action())
        bands.append(info["in_band_fraction"])
        contacts.append(info["contact_fraction"])
    assert info["goal_distance"] < 0.015
    first = int(np.flatnonzero(np.array(contacts) > 0)[0])
    assert np.mean(bands[first + 1 :]) > 0.9  # in the safe band from first contact on
    assert info["max_contact_force"] < 60.0


def test_push_expert_moves_the_cube_to_the_target() -> None:
    env = PushEnv()
    successes = 0
    for seed in range(4):
        env.reset(seed=seed, options={"cube_mass": 0.3})
        for _ in range(env.max_steps):
            _, _, terminated, truncated, info = env.step(env.expert_action())
            if terminated or truncated:
                break
        successes += int(info["is_success"])
    assert successes >= 3


def test_push_wrong_believed_mass_leaves_the_cube_off_target() -> None:
    """The lag μ·m·g/K makes the believed mass visible where the cube stops."""
    env = PushEnv()
    final: dict[float, list[float]] = {0.1: [], 0.5: [], 1.0: []}
    for seed in (1000, 1003, 1005):
        for belief, dists in final.items():
            env.reset(seed=seed, options={"cube_mass": 0.5})
            for _ in range(env.max_steps):
                _, _, _, _, info = env.step(env.expert_action(belief))
            dists.append(info["cube_distance"])
    assert max(final[0.5]) < 0.02
    # On every layout the wrong beliefs end clearly further off than the truth.
    short = np.subtract(final[0.1], final[0.5])
    past = np.subtract(final[1.0], final[0.5])
    assert short.min() > 0.01 and past.min() > 0.03


def test_bad_reset_options_raise() -> None:
    with pytest.raises(ValueError, match="desk_height"):
        WipeEnv().reset(options={"desk_height": 1.5})
    with pytest.raises(ValueError, match="out of reach"):
        WipeEnv().reset(options={"goal": (2.0, 0.0)})
    with pytest.raises(ValueError, match="cube_mass"):
        PushEnv().reset(options={"cube_mass": 0.0})


def test_render_rgb_array_frames() -> None:
    """Real headless rendering (EGL, set up in conftest)."""
    env = WipeEnv(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame is not None and frame.shape == (120, 160, 3)
    assert frame.std() > 5  # an actual image, not a blank buffer
    env.close()


def test_random_wipe_goal_is_never_on_top_of_the_start() -> None:
    # Seed 1826927885 drew a goal ~1 cm from the start: the episode ended at its second
    # tick, and a session's system-ID probe got no slices at all.
    env = WipeEnv()
    for seed in [1826927885, *range(60)]:
        env.reset(seed=seed, options={"desk_height": 0.84})
        gap = float(np.linalg.norm(env.scene.tool_pos[:2] - env.goal))
        assert gap > 2 * WIPE_GOAL_TOLERANCE, (seed, gap)
    env.close()
