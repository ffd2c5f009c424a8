"""Per-step reward of the robot, CrowdNav-style priority of branches.

One branch applies per step, checked in this order (as in CrowdNav and CrowdNav_DSRNN):

1. collision: ``collision_penalty``;
2. success: ``success_reward``;
3. discomfort (``d_min < discomfort_dist``): ``(d_min - discomfort_dist) * discomfort_scale * dt``;
4. otherwise progress: ``progress_scale * (previous distance to goal - distance to goal)``.

A timeout step gets the branch it would get without the timeout (truncation is not an outcome).
``reward=navistar``: +10 / -20 / 0.25 m, 10 / progress 2. ``reward=crowdnav``: +1 / -0.25 /
0.2 m, 0.5 / no progress term.
"""
from __future__ import annotations

import torch
from torch import Tensor

from navidiff.sim.config import RewardConfig

_PRESETS: dict[str, dict[str, float]] = {
    "navistar": dict(
        success_reward=10.0, collision_penalty=-20.0, discomfort_dist=0.25, discomfort_scale=10.0, progress_scale=2.0
    ),
    "crowdnav": dict(
        success_reward=1.0, collision_penalty=-0.25, discomfort_dist=0.2, discomfort_scale=0.5, progress_scale=0.0
    ),
}


def reward_preset(name: str) -> RewardConfig:
    """The published numbers of reward ``name`` (``"navistar"`` or ``"crowdnav"``)."""
    if name not in _PRESETS:
        raise ValueError(f"env.reward.name={name!r}: expected one of {tuple(_PRESETS)}")
    return RewardConfig(name=name, **_PRESETS[name])


def compute_reward(
    cfg: RewardConfig,
    *,
    collided: Tensor,
    success: Tensor,
    d_min: Tensor,
    prev_dist: Tensor,
    dist: Tensor,
    dt: float,
) -> Tensor:
    """Reward of one step.

    Args:
        cfg: reward numbers (the values of ``cfg`` are used as given, whatever ``cfg.name``).
        collided: (B,) bool.
        success: (B,) bool.
        d_min: (B,) robot-agent boundary distance of the step.
        prev_dist: (B,) robot-goal distance before the step.
        dist: (B,) robot-goal distance after the step.
        dt: control step, s.

    Returns:
        (B,) reward in the dtype of ``d_min``.
    """
    discomfort = d_min < cfg.discomfort_dist
    shaped = torch.where(
        discomfort,
        (d_min - cfg.discomfort_dist) * (cfg.discomfort_scale * dt),
        (prev_dist - dist) * cfg.progress_scale,
    )
    shaped = torch.where(success, cfg.success_reward, shaped)
    return torch.where(collided, cfg.collision_penalty, shaped)
