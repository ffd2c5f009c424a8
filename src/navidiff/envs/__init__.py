"""TorchRL environments of navidiff; importing this package registers ``navidiff/CrowdNav-v0``."""
from __future__ import annotations

from navidiff.envs.crowdnav import CrowdNavEnv
from navidiff.envs.factory import make_env, make_env_config
from navidiff.envs.gym_wrapper import CrowdNavGymEnv, register_envs
from navidiff.envs.transforms import HistoryTransform, RobotCentricTransform

register_envs()

__all__ = [
    "CrowdNavEnv",
    "CrowdNavGymEnv",
    "HistoryTransform",
    "RobotCentricTransform",
    "make_env",
    "make_env_config",
    "register_envs",
]
