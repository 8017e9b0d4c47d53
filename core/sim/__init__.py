"""Scenes, parameters and Gymnasium environments; importing registers the env ids."""

from gymnasium.envs.registration import register, registry

ENV_IDS = ("CoachLab/Wipe-v0", "CoachLab/Push-v0")

if "CoachLab/Wipe-v0" not in registry:
    register(id="CoachLab/Wipe-v0", entry_point="core.sim.envs:WipeEnv", max_episode_steps=120)
if "CoachLab/Push-v0" not in registry:
    register(id="CoachLab/Push-v0", entry_point="core.sim.envs:PushEnv", max_episode_steps=200)
