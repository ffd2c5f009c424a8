"""The crowd simulator, plain torch (never imports torchrl); see docs/sim_contract.md.

`CrowdSim` and `StepResult` are imported lazily so that ``navidiff.sim.config`` and the leaf
modules load without pulling in the human policies and scene sampling.
"""
from __future__ import annotations

from typing import Any

from navidiff.sim.config import EnvConfig, OrcaConfig, RewardConfig, RobotConfig, SocialForceConfig
from navidiff.sim.rewards import compute_reward, reward_preset
from navidiff.sim.state import CrowdState

__all__ = [
    "CrowdSim",
    "CrowdState",
    "EnvConfig",
    "OrcaConfig",
    "RewardConfig",
    "RobotConfig",
    "SocialForceConfig",
    "StepResult",
    "compute_reward",
    "reward_preset",
]

_LAZY = {"CrowdSim": "navidiff.sim.core", "StepResult": "navidiff.sim.core"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'navidiff.sim' has no attribute {name!r}")
