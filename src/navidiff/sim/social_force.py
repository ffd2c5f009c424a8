"""Batched social-force human policy, as CrowdNav_DSRNN's `SOCIAL_FORCE` policy.

For each real agent ``i`` (all other real agents ``j`` are observed, 360 degree field of view)::

    e_i   = (g_i - p_i) / |g_i - p_i|
    a_i   = KI * (v_pref_i * e_i - v_i)
            + sum_{j != i} A * exp((r_i + r_j - |p_i - p_j|) / B) * (p_i - p_j) / |p_i - p_j|
    v_new = v_i + a_i * dt, then norm-clipped to v_pref_i

All agents update synchronously from the same state. There is no stop at the goal (DSRNN's agents
keep oscillating around it). The caller integrates ``p += v_new * dt``.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["sf_step"]


def _safe_unit(vec: Tensor, norm: Tensor) -> Tensor:
    """``vec / norm`` where ``norm > 0``, zero where ``norm == 0`` (then ``vec`` is zero too)."""
    positive = norm > 0
    return torch.where(positive, vec / torch.where(positive, norm, torch.ones_like(norm)), 0.0)


def sf_step(
    positions: Tensor,
    velocities: Tensor,
    goals: Tensor,
    radius: Tensor,
    v_pref: Tensor,
    mask: Tensor,
    *,
    A: float,
    B: float,
    KI: float,
    dt: float,
) -> Tensor:
    """One synchronous social-force velocity update of every agent.

    Args:
        positions: (B, N, 2) agent positions.
        velocities: (B, N, 2) current velocities.
        goals: (B, N, 2) goals.
        radius: (B, N) radii.
        v_pref: (B, N) preferred speeds, also the speed limit (0 for static obstacles).
        mask: (B, N) bool, True for a real agent. Padded agents exert no force and get zero
            velocity; their entries may hold anything, NaN included.
        A: interaction strength.
        B: interaction range, m.
        KI: relaxation gain towards the preferred velocity.
        dt: time step, s.

    Returns:
        (B, N, 2) new velocities, same dtype and device as ``positions``.

    An agent standing exactly on its goal gets no goal term, and two coincident agents exert no
    force on each other (the direction is undefined); otherwise the formula above is unchanged.
    """
    real = mask[..., None]  # (B, N, 1)
    p = torch.where(real, positions, 0.0)
    v = torch.where(real, velocities, 0.0)
    g = torch.where(real, goals, 0.0)
    r = torch.where(mask, radius, 0.0)
    vp = torch.where(mask, v_pref, 0.0)

    to_goal = g - p
    e = _safe_unit(to_goal, torch.linalg.vector_norm(to_goal, dim=-1, keepdim=True))
    acc = KI * (vp[..., None] * e - v)

    diff = p[:, :, None, :] - p[:, None, :, :]  # (B, N, N, 2): p_i - p_j
    dist = torch.linalg.vector_norm(diff, dim=-1)  # (B, N, N)
    n = p.shape[1]
    eye = torch.eye(n, dtype=torch.bool, device=p.device)
    pair = mask[:, :, None] & mask[:, None, :] & ~eye
    mag = A * torch.exp((r[:, :, None] + r[:, None, :] - dist) / B)
    mag = torch.where(pair, mag, 0.0)
    acc = acc + (mag[..., None] * _safe_unit(diff, dist[..., None])).sum(dim=2)

    new_v = v + acc * dt
    speed = torch.linalg.vector_norm(new_v, dim=-1, keepdim=True)
    too_fast = speed > vp[..., None]
    # DSRNN rescales as v / |v| * v_pref; keep that operation order
    clipped = new_v / torch.where(too_fast, speed, torch.ones_like(speed)) * vp[..., None]
    new_v = torch.where(too_fast, clipped, new_v)
    return torch.where(real, new_v, 0.0)
