"""CrowdNav's discrete action set and one-step lookahead (``propagate`` with ``query_env=False``), batched.

Everything here is plain torch over ``B`` envs and ``A`` candidate actions at once; no Python loop
runs over envs, humans or actions.

* `action_set`: 5 exponentially spaced speeds x 16 headings plus the stop action (81 actions), in
  the frame the policy commands in (`candidate_commands` turns them into the env's commands).
* `propagate`: the robot moves with each candidate for one step (the env's kinematics), the humans
  at their current (observed) velocity; the world-frame next observations (B, A, ...).
* `lookahead_reward`: the env's reward function on the propagated step (swept collision check,
  success, discomfort; ``reward=crowdnav`` gives CrowdNav's ``compute_reward``).
* `lookahead_values`: ``R(s, a) + gamma^(dt v_pref) V(s'_a)`` with one forward of the value network
  over all B x A propagated states.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import torch
from torch import Tensor

from navidiff.envs.action_frame import robot_to_world
from navidiff.envs.transforms import robot_centric
from navidiff.sim.collision import pairwise_swept_distance
from navidiff.sim.config import RewardConfig
from navidiff.sim.kinematics import holonomic, unicycle
from navidiff.sim.rewards import compute_reward

__all__ = ["Propagated", "action_set", "candidate_commands", "lookahead_reward", "lookahead_values", "propagate",
           "speed_fractions"]

STOP = 0  # index of the stop action (0, 0) in `action_set`


def speed_fractions(samples: int = 5, dtype: torch.dtype = torch.float32) -> Tensor:
    """(samples,) CrowdNav's speeds as fractions of v_pref: ``(exp((i + 1) / samples) - 1) / (e - 1)``."""
    i = torch.arange(samples, dtype=torch.float64)
    return (torch.expm1((i + 1) / samples) / (math.e - 1.0)).to(dtype)


def action_set(kinematics: str, v_pref: Tensor, dt: float, speed_samples: int = 5,
               rotation_samples: int = 16) -> Tensor:
    """CrowdNav's action space: ``[stop, (rotation_0, speed_0), (rotation_0, speed_1), ...]``.

    Args:
        kinematics: ``holonomic``: ``(s cos r, s sin r)`` with headings ``r`` in
            ``linspace(0, 2 pi, rotation_samples, endpoint=False)``, in the policy's frame (robot-centric:
            heading 0 points at the goal; world: the world +x axis). ``unicycle``: ``(s, r / dt)``, the
            rotation ``r`` in ``linspace(-pi/4, pi/4, rotation_samples)`` per step as a turn rate.
        v_pref: (B,) preferred speeds; speeds are ``speed_fractions * v_pref``.
        dt: the env's control period (unicycle turn rates).

    Returns:
        (B, 1 + rotation_samples * speed_samples, 2) commands; index 0 is the stop action (0, 0).
    """
    if kinematics not in ("holonomic", "unicycle"):
        raise ValueError(f"env.robot.kinematics={kinematics!r}: allowed: holonomic, unicycle")
    dtype = v_pref.dtype
    speeds = speed_fractions(speed_samples, dtype).to(v_pref.device)
    if kinematics == "holonomic":
        rot = torch.arange(rotation_samples, dtype=torch.float64) * (2 * math.pi / rotation_samples)
    else:
        rot = torch.linspace(-math.pi / 4, math.pi / 4, rotation_samples, dtype=torch.float64)
    rot = rot.to(dtype=dtype, device=v_pref.device)
    r, s = rot.repeat_interleave(speed_samples), speeds.repeat(rotation_samples)  # rotation-major, as CrowdNav
    if kinematics == "holonomic":
        unit = torch.stack((s * torch.cos(r), s * torch.sin(r)), dim=-1)  # (A-1, 2) in units of v_pref
        moves = unit.unsqueeze(0) * v_pref.reshape(-1, 1, 1)
    else:
        moves = torch.stack((s.unsqueeze(0) * v_pref.reshape(-1, 1), (r / dt).expand(v_pref.numel(), -1)), dim=-1)
    return torch.cat((moves.new_zeros(moves.shape[0], 1, 2), moves), dim=1)


def candidate_commands(actions: Tensor, robot_state: Tensor, kinematics: str, action_frame: str,
                       max_angular_speed: float) -> Tensor:
    """(B, A, 2) actions of `action_set` -> the env's commands (B, A, 2), clamped into the action box.

    Holonomic robot-frame actions are rotated to the world frame (+x towards the goal -> world), as
    `navidiff.envs.action_frame.RobotCentricAction` does; world-frame and unicycle actions pass as they are.
    """
    v_pref = robot_state[:, 7].reshape(-1, 1, 1)
    if kinematics == "holonomic":
        if action_frame == "robot":
            actions = robot_to_world(actions, robot_state.unsqueeze(1))
        return torch.maximum(torch.minimum(actions, v_pref), -v_pref)
    v = torch.minimum(actions[..., 0:1], v_pref).clamp_min(0.0)
    return torch.cat((v, actions[..., 1:2].clamp(-max_angular_speed, max_angular_speed)), dim=-1)


class Propagated(NamedTuple):
    """World-frame next observations of every (env, candidate), as the env would write them.

    robot_state (B, A, 9) ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``; agents (B, A, N, 5)
    ``[px, py, vx, vy, radius]`` (padded rows 0); robot_vel (B, A, 2) the velocity applied over the step.
    """

    robot_state: Tensor
    agents: Tensor
    robot_vel: Tensor


def propagate(robot_state: Tensor, agents: Tensor, mask: Tensor, commands: Tensor, *, dt: float,
              kinematics: str, max_angular_speed: float) -> Propagated:
    """One step of the robot under each command and of the humans at constant velocity.

    Args:
        robot_state: (B, 9) world-frame robot observation; agents: (B, N, 5); mask: (B, N) real agents.
        commands: (B, A, 2) env commands (`candidate_commands`).
        dt: control period; kinematics, max_angular_speed: the env's robot (`navidiff.sim.kinematics`).

    Returns:
        `Propagated` with the robot moved by ``v dt`` (holonomic: ``v`` = the norm-clipped command,
        heading along ``v``; unicycle: turn by ``omega dt`` first, then move) and each real agent by its
        observed velocity ``dt`` (static obstacles have zero velocity).
    """
    b, a, _ = commands.shape
    flat = commands.reshape(b * a, 2)
    v_pref = robot_state[:, 7].repeat_interleave(a)
    theta = robot_state[:, 8].repeat_interleave(a)
    if kinematics == "holonomic":
        vel, heading = holonomic(flat, v_pref, theta)
    else:
        vel, heading = unicycle(flat, v_pref, theta, max_angular_speed=max_angular_speed, dt=dt)
    vel, heading = vel.reshape(b, a, 2), heading.reshape(b, a, 1)
    rest = robot_state.unsqueeze(1).expand(b, a, 9)
    robot = torch.cat((rest[..., 0:2] + vel * dt, vel, rest[..., 4:8], heading), dim=-1)
    moved = torch.cat((agents[..., 0:2] + agents[..., 2:4] * dt, agents[..., 2:]), dim=-1)
    moved = torch.where(mask.unsqueeze(-1), moved, 0.0)
    return Propagated(robot, moved.unsqueeze(1).expand(b, a, *moved.shape[1:]), vel)


def lookahead_reward(reward_cfg: RewardConfig, robot_state: Tensor, agents: Tensor, mask: Tensor,
                     prop: Propagated, dt: float) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The env's reward of each propagated step: (reward, d_min, collided, success), each (B, A).

    ``d_min``: the smallest robot-agent boundary distance over the step, robot and agents moving
    linearly (the env's swept check; +inf without agents); collision ``d_min < 0``; success: the
    robot's new centre within its radius of the goal, without collision; then `compute_reward`
    (collision > success > discomfort > progress, the env's priorities).
    """
    radius = robot_state[:, 4:5]
    pair = pairwise_swept_distance(robot_state[:, None, 0:2], prop.robot_vel, radius, agents[:, None, :, 0:2],
                                   agents[:, None, :, 2:4], agents[:, None, :, 4], dt)  # (B, A, N)
    if pair.shape[-1]:
        d_min = torch.where(mask.unsqueeze(1), pair, torch.inf).amin(-1)
    else:
        d_min = pair.new_full(pair.shape[:-1], torch.inf)
    goal = robot_state[:, None, 5:7]
    dist = torch.linalg.vector_norm(prop.robot_state[..., 0:2] - goal, dim=-1)
    prev = torch.linalg.vector_norm(robot_state[:, None, 0:2] - goal, dim=-1)
    collided = d_min < 0
    success = (dist < radius) & ~collided
    reward = compute_reward(reward_cfg, collided=collided, success=success, d_min=d_min, prev_dist=prev, dist=dist,
                            dt=dt)
    return reward, d_min, collided, success


def lookahead_values(value_fn: Callable[..., Tensor], robot_state: Tensor, agents: Tensor, mask: Tensor,
                     is_static: Tensor, commands: Tensor, *, dt: float, gamma: float, kinematics: str,
                     max_angular_speed: float, reward_cfg: RewardConfig, use_heading: bool,
                     bootstrap_terminal: bool = True) -> Tensor:
    """(B, A) values ``R(s, a) + gamma^(dt v_pref) V(s'_a)`` of the commands (B, A, 2).

    ``value_fn(robot_rc, agents_rc, mask, is_static) -> (B A, 1)`` runs once on all B x A propagated
    states in the robot-centric frame (`robot_centric` of each propagated state). ``bootstrap_terminal``
    false: ``V(s')`` is dropped where the propagated step collides or succeeds (CrowdNav adds it always).
    """
    b, a, _ = commands.shape
    prop = propagate(robot_state, agents, mask, commands, dt=dt, kinematics=kinematics,
                     max_angular_speed=max_angular_speed)
    reward, _, collided, success = lookahead_reward(reward_cfg, robot_state, agents, mask, prop, dt)
    n = agents.shape[1]
    mask_a = mask.unsqueeze(1).expand(b, a, n)
    robot_rc, agents_rc = robot_centric(prop.robot_state, prop.agents, mask_a, use_heading)
    value = value_fn(robot_rc.reshape(b * a, -1), agents_rc.reshape(b * a, n, -1), mask_a.reshape(b * a, n),
                     is_static.unsqueeze(1).expand(b, a, n).reshape(b * a, n)).reshape(b, a)
    if not bootstrap_terminal:
        value = torch.where(collided | success, 0.0, value)
    discount = gamma ** (dt * robot_state[:, 7:8])
    return reward + discount * value
