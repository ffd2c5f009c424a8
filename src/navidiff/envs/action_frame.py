"""The frame of a learned robot's holonomic command, and its rotation to the world frame.

The actor reads the robot-centric observation (+x towards the goal) and, for a holonomic robot,
commands its velocity in that same frame: `RobotCentricAction` (a training-env transform) rotates
it to the world frame before the simulator. (The robot starts at a uniform angle on the circle and
the robot-centric observation does not carry that angle, so a world-frame command could not be
inferred from it.) `ActionToWorld` is the same rotation as a policy module, for bare-env rollouts.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.envs.transforms import Transform

from navidiff.keys import ACTION, ROBOT_STATE

__all__ = ["ACTION_FRAMES", "ActionToWorld", "RobotCentricAction", "action_frame_of", "robot_to_world"]

ACTION_FRAMES = ("robot", "world")


def robot_to_world(action: Tensor, robot: Tensor) -> Tensor:
    """(..., 2) velocity in the robot-centric frame (+x to the goal) -> world frame; ``robot`` (..., 9)."""
    to_goal = robot[..., 5:7] - robot[..., 0:2]
    rot = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    c, s = torch.cos(rot).to(action.dtype), torch.sin(rot).to(action.dtype)
    ax, ay = action[..., 0], action[..., 1]
    return torch.stack((ax * c - ay * s, ax * s + ay * c), dim=-1)


class RobotCentricAction(Transform):
    """Env transform: the policy's ``ACTION`` (robot-centric, holonomic) -> world frame for the simulator.

    Inverse-only (``in_keys_inv = [ACTION]``): TorchRL applies it to a shallow copy of the step
    input, so the collected ``ACTION`` stays the policy's own (robot-centric) sample, whose
    log-prob the PPO ratio needs. Reads the current ``ROBOT_STATE`` (world) of the same input.
    The rotation keeps the norm, so the simulator's ``v_pref`` clip acts as without it.
    """

    def __init__(self) -> None:
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[ACTION], out_keys_inv=[ACTION])

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(ACTION, robot_to_world(tensordict.get(ACTION), tensordict.get(ROBOT_STATE)))
        return tensordict


class ActionToWorld(nn.Module):
    """``(action, robot_state)`` -> world-frame action: `RobotCentricAction` as a policy module."""

    def forward(self, action: Tensor, robot: Tensor) -> Tensor:
        return robot_to_world(action, robot)


def action_frame_of(action_frame: str, kinematics: str) -> str:
    """The frame the actor commands in: ``action_frame`` for a holonomic robot, ``world`` for a unicycle.

    (A unicycle's ``(v, omega)`` is already relative to the robot's heading.)
    """
    if action_frame not in ACTION_FRAMES:
        raise ValueError(f"action_frame={action_frame!r}: allowed: {', '.join(ACTION_FRAMES)}")
    return action_frame if kinematics == "holonomic" else "world"
