"""Straight-line robot: heads for its goal at its preferred speed, ignoring everyone."""
from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor

from navidiff import keys


def straight_to_goal(robot_state: Tensor, time_step: float) -> Tensor:
    """Holonomic command towards the goal, slowing so as not to overshoot it in one step.

    Args:
        robot_state: (B, 9) ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``.
        time_step: control period in seconds.

    Returns:
        action (B, 2): ``(vx, vy)`` with norm ``min(v_pref, distance / time_step)``.
    """
    delta = robot_state[..., 5:7] - robot_state[..., 0:2]
    dist = delta.norm(dim=-1, keepdim=True)
    speed = torch.minimum(robot_state[..., 7:8], dist / time_step)
    return delta / dist.clamp_min(1e-9) * speed


def make_linear_policy(time_step: float) -> TensorDictModule:
    """``robot_state`` (B, 9) -> ``action`` (B, 2), holonomic robots only."""

    class _Linear(torch.nn.Module):
        def forward(self, robot_state: Tensor) -> Tensor:
            return straight_to_goal(robot_state, time_step)

    return TensorDictModule(_Linear(), in_keys=[keys.ROBOT_STATE], out_keys=[keys.ACTION])
