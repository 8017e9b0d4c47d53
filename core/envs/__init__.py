"""The tasks' Gymnasium environments: a scene (`core.sim`) driven through the control
stack (`core.control`); importing registers the env ids."""

from gymnasium.envs.registration import register, registry

from core.envs.stack_envs import (
    CONTACT_MIN_FORCE,
    MIN_START_GOAL_DISTANCE,
    PUSH_SUCCESS_DISTANCE,
    SAFE_MAX_FORCE,
    WIPE_GOAL_TOLERANCE,
    PushEnv,
    TaskEnv,
    WipeEnv,
    push_stack_config,
    wipe_stack_config,
)

ENV_IDS = ("CoachLab/Wipe-v0", "CoachLab/Push-v0")

if "CoachLab/Wipe-v0" not in registry:
    register(id="CoachLab/Wipe-v0", entry_point="core.envs:WipeEnv", max_episode_steps=120)
if "CoachLab/Push-v0" not in registry:
    register(id="CoachLab/Push-v0", entry_point="core.envs:PushEnv", max_episode_steps=200)

__all__ = [
    "CONTACT_MIN_FORCE",
    "ENV_IDS",
    "MIN_START_GOAL_DISTANCE",
    "PUSH_SUCCESS_DISTANCE",
    "SAFE_MAX_FORCE",
    "WIPE_GOAL_TOLERANCE",
    "PushEnv",
    "TaskEnv",
    "WipeEnv",
    "push_stack_config",
    "wipe_stack_config",
]
