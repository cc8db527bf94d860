"""Gymnasium environments. `appl/MetaNav-v0` is the APPL meta-environment (seed Sec. 3)."""

import gymnasium as gym

from appl.envs.meta_env import MetaEnvConfig, MetaNavEnv

ENV_ID = "appl/MetaNav-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="appl.envs.meta_env:MetaNavEnv")

__all__ = ["ENV_ID", "MetaEnvConfig", "MetaNavEnv"]
