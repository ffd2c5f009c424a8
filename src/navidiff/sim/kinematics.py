"""Robot kinematics: the action of one control step -> velocity and heading.

``holonomic``: the action is a velocity ``(vx, vy)``, norm-clipped to ``v_pref`` (its direction is
kept); the heading follows the velocity while the robot moves and is kept while it stands.

``unicycle``: the action is ``(v, omega)``, a forward speed clipped to ``[0, v_pref]`` (CrowdNav's
unicycle robot never reverses: its speeds lie in ``[0, v_pref]``) and a turn rate clipped to
``[-max_angular_speed, max_angular_speed]``. The robot first turns, ``theta += omega * dt``, then
moves with ``v (cos theta, sin theta)`` over the step (CrowdNav's rotate-then-move order).
Headings are wrapped to ``(-pi, pi]``.
"""
from __future__ import annotations

import torch
from torch import Tensor

from navidiff.sim.config import RobotConfig


def holonomic(action: Tensor, v_pref: Tensor, theta: Tensor) -> tuple[Tensor, Tensor]:
    """Norm-clipped velocity command.

    Args:
        action: (B, 2) commanded velocity.
        v_pref: (B,) speed limit.
        theta: (B,) current heading.

    Returns:
        velocity (B, 2) and heading (B,).
    """
    speed = torch.linalg.vector_norm(action, dim=-1)
    tiny = torch.finfo(action.dtype).tiny
    scale = (v_pref / speed.clamp_min(tiny)).clamp(max=1.0)
    vel = action * scale.unsqueeze(-1)
    heading = torch.atan2(vel[..., 1], vel[..., 0])
    return vel, torch.where(speed > 0, heading, theta)


def unicycle(
    action: Tensor, v_pref: Tensor, theta: Tensor, *, max_angular_speed: float, dt: float
) -> tuple[Tensor, Tensor]:
    """Forward speed and turn rate, turn first then move.

    Args:
        action: (B, 2) ``(v, omega)``.
        v_pref: (B,) speed limit; ``v`` is clipped to ``[0, v_pref]``.
        theta: (B,) current heading.
        max_angular_speed: rad/s, ``omega`` is clipped to ``[-max, max]``.
        dt: control step, s.

    Returns:
        velocity (B, 2) and new heading (B,).
    """
    v = torch.minimum(action[..., 0].clamp_min(0.0), v_pref)
    omega = action[..., 1].clamp(-max_angular_speed, max_angular_speed)
    new_theta = theta + omega * dt
    cos, sin = torch.cos(new_theta), torch.sin(new_theta)
    vel = torch.stack((v * cos, v * sin), dim=-1)
    return vel, torch.atan2(sin, cos)


def robot_velocity(
    cfg: RobotConfig, action: Tensor, v_pref: Tensor, theta: Tensor, dt: float
) -> tuple[Tensor, Tensor]:
    """Dispatch on ``cfg.kinematics``; returns velocity (B, 2) and heading (B,)."""
    if cfg.kinematics == "holonomic":
        return holonomic(action, v_pref, theta)
    if cfg.kinematics == "unicycle":
        return unicycle(action, v_pref, theta, max_angular_speed=cfg.max_angular_speed, dt=dt)
    raise ValueError(f"env.robot.kinematics={cfg.kinematics!r}: expected 'holonomic' or 'unicycle'")


def action_bounds(cfg: RobotConfig) -> tuple[list[float], list[float]]:
    """Low and high corners of the action box (the box the action spec declares).

    Holonomic: ``[-v_pref, v_pref]^2`` (inside it the command is still norm-clipped to the
    ``v_pref`` disc). Unicycle: ``v`` in ``[0, v_pref]``, ``omega`` in ``[-max, max]``.
    """
    if cfg.kinematics == "unicycle":
        return [0.0, -cfg.max_angular_speed], [cfg.v_pref, cfg.max_angular_speed]
    return [-cfg.v_pref, -cfg.v_pref], [cfg.v_pref, cfg.v_pref]
