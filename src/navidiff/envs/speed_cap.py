"""The preference's speed as a cap on a learned robot's command (``speed_cap``, conf/config.yaml).

A person who asks for "slowly" (``speed_fraction`` f < 1 of the episode's ``preference``) gets a robot
whose command never exceeds ``f * v_pref``: `cap_speed` shrinks a holonomic (vx, vy) radially onto the
``f * v_pref`` disc (a unicycle's v to at most ``f * v_pref``, omega untouched). At f = 1 it is the
simulator's own ``v_pref`` clip, so the default preference (Table I) runs exactly as without it.

``speed_cap`` (`SPEED_CAPS`): ``none``; ``deploy``: the cap is a governor after the trained policy,
applied wherever it runs (`SpeedCap` in `navidiff.deploy.DeployPolicy`: validation, evaluation,
``recipes/navigate.py``, the Planner) while training collects uncapped, exactly as without it;
``train``: also in the training env (`SpeedCapAction`, an inverse-only transform like
`RobotCentricAction`: the collected ``ACTION`` stays the policy's own sample, whose log-prob the PPO
ratio needs, as with the simulator's ``v_pref`` clip), so the policy learns with it. A policy saved
without it never has it, whatever the config of a later evaluation.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.envs.transforms import Transform

from navidiff.keys import ACTION, PREFERENCE, ROBOT_STATE
from navidiff.sim.kinematics import holonomic

__all__ = ["SPEED_CAPS", "SpeedCap", "SpeedCapAction", "cap_speed", "check_speed_cap"]

SPEED_CAPS = ("none", "deploy", "train")  # speed_cap: where the cap applies (module docstring)

V_PREF_COLUMN = 7  # ROBOT_STATE (B, 9) = [px, py, vx, vy, radius, gx, gy, v_pref, theta]
SPEED_COLUMN = 2  # PREFERENCE (B, 3) = [social_distance, passing_side, speed_fraction]


def check_speed_cap(value: object) -> str:
    """The run config's ``speed_cap`` as one of `SPEED_CAPS` (null / false, as in configs before it: ``none``);
    anything else raises naming the field."""
    if value is None or value is False:
        return "none"
    if value not in SPEED_CAPS:
        raise ValueError(f"speed_cap={value!r}: allowed: {', '.join(SPEED_CAPS)} (none: no cap; deploy: the "
                         "deployed policy's command capped at speed_fraction * v_pref; train: in training too)")
    return str(value)


def cap_speed(action: Tensor, robot: Tensor, preference: Tensor, unicycle: bool = False) -> Tensor:
    """``action`` (..., 2) capped at ``preference[..., 2] * robot[..., 7]`` (radially; unicycle: v only)."""
    limit = (preference[..., SPEED_COLUMN] * robot[..., V_PREF_COLUMN]).to(action.dtype)
    if unicycle:
        return torch.stack((torch.minimum(action[..., 0], limit), action[..., 1]), dim=-1)
    return holonomic(action, limit, torch.zeros_like(limit))[0]  # the simulator's own norm clip, at the lower limit


class SpeedCapAction(Transform):
    """Env transform: the policy's ``ACTION`` -> `cap_speed` of it for the simulator (inverse-only).

    Reads the step input's ``ROBOT_STATE`` and ``PREFERENCE`` (the current observation); the frame of
    ``ACTION`` does not matter (the cap is radial), so it may sit before or after `RobotCentricAction`.
    """

    def __init__(self, unicycle: bool = False) -> None:
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[ACTION], out_keys_inv=[ACTION])
        self.unicycle = bool(unicycle)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = cap_speed(tensordict.get(ACTION), tensordict.get(ROBOT_STATE), tensordict.get(PREFERENCE),
                           self.unicycle)
        tensordict.set(ACTION, action)
        return tensordict


class SpeedCap(nn.Module):
    """``(action (B, 2), robot_state (B, 9), preference (B, 3))`` -> the capped action: `SpeedCapAction` as a
    policy module."""

    def __init__(self, unicycle: bool = False) -> None:
        super().__init__()
        self.unicycle = bool(unicycle)

    def forward(self, action: Tensor, robot: Tensor, preference: Tensor) -> Tensor:
        return cap_speed(action, robot, preference, self.unicycle)
