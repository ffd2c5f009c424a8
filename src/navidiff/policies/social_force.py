"""Social-force robot: CrowdNav_DSRNN's ``SOCIAL_FORCE`` policy driving the robot.

The robot is agent 0 of one :func:`navidiff.sim.social_force.sf_step` call and every real human
and static obstacle an agent it is pushed away from::

    a   = KI * (v_pref * e - v) + sum_j A * exp((r + r_j - |p - p_j|) / B) * (p - p_j) / |p - p_j|
    v'  = v + a * dt, norm-clipped to v_pref

with ``e`` the unit vector to the goal and ``v`` the robot's previous velocity (``robot_state``
columns 2-3, the velocity applied during the last step). Only the robot's row is used; the other
agents' goals and speeds never enter it. As in DSRNN there is no slow-down at the goal.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from navidiff.policies.common import clamp_to_action_box
from navidiff.sim.social_force import sf_step

__all__ = ["SocialForceRobot", "sf_robot_action"]


def sf_robot_action(
    robot_state: Tensor,
    agents: Tensor,
    agent_mask: Tensor,
    *,
    time_step: float,
    A: float = 2.0,
    B: float = 1.0,
    KI: float = 1.0,
    preference: Tensor | None = None,
) -> Tensor:
    """The robot's social-force velocity.

    Args:
        robot_state: (B, 9) ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``.
        agents: (B, N, 5) ``[px, py, vx, vy, radius]`` of humans and static obstacles.
        agent_mask: (B, N) bool, real agents.
        time_step: s, the env's control period.
        A: interaction strength (DSRNN: 2).
        B: m, interaction range (DSRNN: 1).
        KI: relaxation gain towards the preferred velocity (DSRNN: 1).
        preference: (B, 3) ``[social_distance, passing_side, speed_fraction]`` or None; given, the
            robot's desired speed (and speed cap) is ``speed_fraction * v_pref`` (distance and side
            have no meaning for social force).

    Returns:
        action (B, 2) holonomic ``(vx, vy)`` with norm at most ``v_pref``, clamped to the action
        box ``[-v_pref, v_pref]^2`` so that float rounding never leaves the env's action spec.
    """
    pos_a = agents[..., 0:2]
    ones = agent_mask.new_ones((agent_mask.shape[0], 1))
    v_pref = robot_state[:, 7:8] if preference is None else robot_state[:, 7:8] * preference[:, 2:3].to(robot_state)
    vel = sf_step(
        torch.cat((robot_state[:, None, 0:2], pos_a), 1),
        torch.cat((robot_state[:, None, 2:4], agents[..., 2:4]), 1),
        torch.cat((robot_state[:, None, 5:7], pos_a), 1),  # the others' goals are unused
        torch.cat((robot_state[:, 4:5], agents[..., 4]), 1),
        torch.cat((v_pref, torch.zeros_like(agents[..., 4])), 1),
        torch.cat((ones, agent_mask), 1),
        A=A,
        B=B,
        KI=KI,
        dt=time_step,
    )[:, 0]
    return clamp_to_action_box(vel, robot_state)


class SocialForceRobot(nn.Module):
    """Social-force robot policy module (wrap it in a ``TensorDictModule``, see ``policies/factory.py``).

    in_keys: ``robot_state`` (B, 9), ``agents`` (B, N, 5), ``agent_mask`` (B, N) -> out_keys:
    ``action`` (B, 2) holonomic ``(vx, vy)``.

    Args:
        time_step: s, the env's control period.
        A: interaction strength.
        B: m, interaction range.
        KI: relaxation gain towards the preferred velocity.
    """

    def __init__(self, time_step: float, *, A: float = 2.0, B: float = 1.0, KI: float = 1.0) -> None:
        super().__init__()
        self.params = dict(time_step=float(time_step), A=float(A), B=float(B), KI=float(KI))

    def forward(self, robot_state: Tensor, agents: Tensor, agent_mask: Tensor,
                preference: Tensor | None = None) -> Tensor:
        """(B, 9), (B, N, 5), (B, N) [, preference (B, 3)] -> action (B, 2)."""
        return sf_robot_action(robot_state, agents, agent_mask, preference=preference, **self.params)

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.params.items())
