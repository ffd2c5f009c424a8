"""Preference compliance: does the robot keep the social distance, passing side and speed it was asked for?

Per-episode values from a rollout record (`navidiff.eval.rollout.rollout_events`) that holds the episode's
``preference`` (B, 3) = [social_distance m, passing_side -1/0/+1, speed_fraction] (`keys.PREFERENCE`). Only
alive steps count; humans are the real, non-static agents of ``agent_mask_t``. The formulas are written out
in docs/metrics.md § Preference compliance; the side convention is the one of the teachers' social reward
(`navidiff.rlhf.teachers.social_reward`): side +1 (pass on the right) keeps the human on the robot's left.
"""
from __future__ import annotations

from typing import Mapping

import torch
from torch import Tensor

from navidiff.eval.metrics import masked_mean

__all__ = ["MOVING_FRACTION", "SIDE_RADIUS", "compliance", "human_gap", "pass_sides", "preference_cost",
           "record_preference_terms", "step_passes"]

MOVING_FRACTION = 0.05  # a step is "moving" when the executed speed exceeds this fraction of v_pref
SIDE_RADIUS = 1.5  # m, centre distance within which a human crossing abeam counts as passed (the teachers' side_radius)


def _humans(record: Mapping[str, Tensor]) -> Tensor:
    """(B, T+1, N) bool: real, non-static agents at every state."""
    return record["agent_mask_t"].bool() & ~record["agent_is_static"].bool().unsqueeze(1)


def human_gap(record: Mapping[str, Tensor]) -> Tensor:
    """(B, T) smallest robot-human boundary gap ``|p_h - p_r| - r_h - rho`` at the state after step t; +inf
    where no human is present."""
    rel = record["agents"][:, 1:] - record["robot"][:, 1:, None, :]  # (B, T, N, 2)
    gap = torch.linalg.vector_norm(rel, dim=-1) - record["agent_radius"][:, None, :] - record["robot_radius"][:, None, None]
    gap = gap.masked_fill(~_humans(record)[:, 1:], float("inf"))
    if gap.shape[-1] == 0:
        return gap.new_full(gap.shape[:2], float("inf"))
    return gap.amin(-1)


def step_passes(rel_a: Tensor, rel_b: Tensor, vel: Tensor, v_pref: Tensor, present: Tensor,
                radius: float = SIDE_RADIUS) -> tuple[Tensor, Tensor]:
    """The passes of one step (definition: `pass_sides`): (..., N) bool ``passed``, (..., N) side (+1 / -1 / 0).

    Args:
        rel_a, rel_b: (..., N, 2) human minus robot position at states t and t + 1; vel: (..., 2) the step's
            executed velocity; v_pref: broadcastable to (...), the step moves when ``|vel|`` exceeds
            ``MOVING_FRACTION * v_pref``; present: (..., N) humans present at both states (and the step alive).
    """
    speed = torch.linalg.vector_norm(vel, dim=-1)
    moving = speed > MOVING_FRACTION * v_pref
    h = (vel / speed.clamp_min(1e-12).unsqueeze(-1)).unsqueeze(-2)  # (..., 1, 2)
    ahead_a, ahead_b = (rel_a * h).sum(-1), (rel_b * h).sum(-1)
    lateral = h[..., 0] * rel_b[..., 1] - h[..., 1] * rel_b[..., 0]
    near = torch.linalg.vector_norm(rel_b, dim=-1) < radius
    passed = moving.unsqueeze(-1) & present & (ahead_a > 0) & (ahead_b <= 0) & near
    return passed, torch.sign(lateral).to(torch.long)


def pass_sides(record: Mapping[str, Tensor], radius: float = SIDE_RADIUS) -> tuple[Tensor, Tensor]:
    """Passes of humans and the side of each: (B, T, N) bool ``passed``, (B, T, N) side (+1 / -1 / 0).

    A pass happens at step t (alive, moving) when a human present at states t and t + 1 goes from ahead
    to abeam-or-behind along the step's heading ``h = v_t / |v_t|``: ``h . (p_h - p_r)`` > 0 at state t
    and <= 0 at state t + 1, within ``radius`` (centre distance) at state t + 1. Its side is
    ``sign(h x (p_h - p_r))`` at state t + 1: +1 (human on the robot's left: the robot passes on the right),
    -1 the opposite, 0 exactly on the heading line.
    """
    rel_a = record["agents"][:, :-1] - record["robot"][:, :-1, None, :]
    rel_b = record["agents"][:, 1:] - record["robot"][:, 1:, None, :]
    humans = _humans(record)
    present = record["alive"].bool().unsqueeze(-1) & humans[:, :-1] & humans[:, 1:]
    return step_passes(rel_a, rel_b, record["robot_vel"], record["v_pref"][:, None], present, radius)


def compliance(record: Mapping[str, Tensor], side_radius: float = SIDE_RADIUS) -> dict[str, Tensor]:
    """(B,) per-episode compliance with the episode's ``preference`` (also returned: ``pref_social_distance``,
    ``pref_side``, ``pref_speed_fraction``, the episode's draw, for episodes.csv).

    ``distance_compliance``: share of alive steps with a human present whose `human_gap` is at least the
    preferred social distance; ``distance_shortfall`` (m): mean of ``max(0, d_pref - gap)`` over those
    steps; ``min_human_gap`` (m): min gap over alive steps (all three NaN without a human);
    ``speed_ratio``: mean executed speed over moving steps / v_pref; ``speed_error``:
    ``|speed_ratio - speed_fraction|`` (NaN without a moving step); ``passes`` (int) and
    ``passes_on_side`` (int, passes on the requested side); ``side_compliance``: their ratio, NaN when no
    side was requested (0) or no pass happened.
    """
    alive = record["alive"].bool()
    pref = record["preference"].to(record["robot"].dtype)
    gap = human_gap(record)
    present = alive & torch.isfinite(gap)
    d_pref = pref[:, 0:1]
    speed = torch.linalg.vector_norm(record["robot_vel"], dim=-1)
    v_pref = record["v_pref"].to(speed.dtype)
    moving = alive & (speed > MOVING_FRACTION * v_pref[:, None])
    ratio = masked_mean(speed, moving) / v_pref
    passed, side = pass_sides(record, side_radius)
    wanted = pref[:, 1].round().to(torch.long)
    n_pass = passed.flatten(1).sum(-1)
    on_side = (passed & (side == wanted[:, None, None])).flatten(1).sum(-1)
    share = on_side.to(torch.float64) / n_pass.clamp_min(1).to(torch.float64)
    cost = preference_cost(record, side_radius)
    pad = gap.new_full((gap.shape[0], 1), float("inf"))  # keeps amin defined for T = 0
    min_gap = torch.cat((torch.where(present, gap, torch.full_like(gap, float("inf"))), pad), -1).amin(-1)
    return {
        "pref_social_distance": pref[:, 0],
        "pref_side": wanted,
        "pref_speed_fraction": pref[:, 2],
        "distance_compliance": masked_mean((gap >= d_pref).to(gap.dtype), present),
        "distance_shortfall": masked_mean((d_pref - gap).clamp_min(0.0), present),
        "min_human_gap": torch.where(torch.isfinite(min_gap), min_gap, torch.full_like(min_gap, float("nan"))),
        "speed_ratio": ratio,
        "speed_error": (ratio - pref[:, 2]).abs(),
        "passes": n_pass,
        "passes_on_side": on_side,
        "side_compliance": torch.where((wanted != 0) & (n_pass > 0), share, torch.full_like(share, float("nan"))),
        "preference_cost": cost,
    }


def record_preference_terms(record: Mapping[str, Tensor], side_radius: float = SIDE_RADIUS) -> tuple[Tensor, Tensor, Tensor]:
    """(B, T) each: the three per-step terms of `navidiff.rlhf.teachers.preference_terms` on a rollout record
    (``dist`` m short of the preferred gap, ``speed`` m/s off the preferred speed, ``side`` wrong-side humans),
    on the pre-step state and the executed velocity, as the teachers' true reward and the learned reward's
    compliance inputs see a step; dead steps hold whatever the record holds (mask them with ``alive``)."""
    from navidiff.rlhf.teachers import preference_terms

    alive = record["alive"]
    b, t = alive.shape
    dtype = record["robot"].dtype
    robot = torch.zeros(b, t, 9, dtype=dtype, device=alive.device)
    robot[..., 0:2] = record["robot"][:, :t]
    robot[..., 4] = record["robot_radius"].to(dtype)[:, None]
    robot[..., 7] = record["v_pref"].to(dtype)[:, None]
    agents = torch.zeros(*record["agents"][:, :t].shape[:-1], 5, dtype=dtype, device=alive.device)
    agents[..., 0:2] = record["agents"][:, :t]
    agents[..., 4] = record["agent_radius"].to(dtype)[:, None]
    humans = record["agent_mask_t"][:, :t].bool() & ~record["agent_is_static"].bool()[:, None]
    pref = record["preference"].to(dtype)[:, None].expand(b, t, 3)
    dist, speed, side = preference_terms(robot, agents, humans, pref, record["robot_vel"].to(dtype), side_radius)
    return dist, speed, side.to(dtype)


def preference_cost(record: Mapping[str, Tensor], side_radius: float = SIDE_RADIUS) -> Tensor:
    """(B,) the scripted teachers' preference terms per second of the episode (lower is better): the mean over
    alive steps of ``w_dist * dist + w_speed * speed + w_side * side`` of `record_preference_terms` at
    navidiff-pref-v1's default weights (10, 1, 1); the part of the teachers' true reward that the env reward
    lacks, divided by dt (NaN without an alive step)."""
    from navidiff.rlhf.teachers import SocialRewardConfig

    w = SocialRewardConfig()
    dist, speed, side = record_preference_terms(record, side_radius)
    return masked_mean(w.w_dist * dist + w.w_speed * speed + w.w_side * side, record["alive"].bool())
