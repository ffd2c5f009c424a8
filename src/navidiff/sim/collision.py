"""Robot-agent boundary distances for collision checks and the discomfort reward.

Boundary distance = centre distance minus both radii; negative means overlap. Padded agents
(``mask=False``) are ignored; an env without any real agent gets ``+inf``.

``swept``: robot and every agent move linearly over the step, from their pre-step positions with
their new velocities. With ``d`` the relative position and ``w`` the relative velocity, the centre
distance ``|d + w t|`` is smallest at ``t* = -d.w / |w|^2``, clamped to ``[0, dt]``.

``pre_step``: NaviSTAR's (CrowdNav_DSRNN's) check of the state before the move only, so an overlap
created during a step is reported one step later.
"""
from __future__ import annotations

import torch
from torch import Tensor



def _masked_min(dist: Tensor, mask: Tensor) -> Tensor:
    if dist.shape[-1] == 0:
        return dist.new_full(dist.shape[:-1], float("inf"))
    return torch.where(mask, dist, float("inf")).amin(dim=-1)


def pairwise_swept_distance(
    robot_pos: Tensor,
    robot_vel: Tensor,
    robot_radius: Tensor,
    pos: Tensor,
    vel: Tensor,
    radius: Tensor,
    dt: float,
) -> Tensor:
    """Minimum boundary distance over ``t in [0, dt]`` between the robot and each agent.

    Args:
        robot_pos, robot_vel: (B, 2) pre-step position and new velocity of the robot.
        robot_radius: (B,).
        pos, vel: (B, N, 2) pre-step positions and new velocities of the agents.
        radius: (B, N).
        dt: step length, s.

    Returns:
        (B, N) boundary distances (padded agents not masked out).
    """
    d = pos - robot_pos.unsqueeze(-2)
    w = vel - robot_vel.unsqueeze(-2)
    dw = (d * w).sum(-1)
    ww = (w * w).sum(-1)
    # ww == 0 implies dw == 0, so 0 / tiny = 0: the distance is constant and t* = 0.
    t = (-dw / ww.clamp_min(torch.finfo(ww.dtype).tiny)).clamp(0.0, dt)
    closest = d + w * t.unsqueeze(-1)
    return torch.linalg.vector_norm(closest, dim=-1) - radius - robot_radius.unsqueeze(-1)


def swept_distance(
    robot_pos: Tensor,
    robot_vel: Tensor,
    robot_radius: Tensor,
    pos: Tensor,
    vel: Tensor,
    radius: Tensor,
    mask: Tensor,
    dt: float,
) -> Tensor:
    """(B,) minimum over real agents of :func:`pairwise_swept_distance`."""
    pair = pairwise_swept_distance(robot_pos, robot_vel, robot_radius, pos, vel, radius, dt)
    return _masked_min(pair, mask)


def pre_step_distance(robot_pos: Tensor, robot_radius: Tensor, pos: Tensor, radius: Tensor, mask: Tensor) -> Tensor:
    """(B,) minimum boundary distance at the given (pre-step) positions."""
    centre = torch.linalg.vector_norm(pos - robot_pos.unsqueeze(-2), dim=-1)
    return _masked_min(centre - radius - robot_radius.unsqueeze(-1), mask)
