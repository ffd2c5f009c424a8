"""Fused CPU pieces of `CrowdSim.step` after the crowd's velocities: the swept robot-agent distance and the
human goal-change decisions, each one Numba pass over the batch instead of ~10 small torch ops.

`swept_distance_fused` is `navidiff.sim.collision.swept_distance` written as a loop: the same expressions in
the same order, in the input dtype (float32 stays float32: the step length and the smallest normal are
passed in that dtype), so the two agree to an ulp of the square root (torch's CPU ``sqrt`` is not always
correctly rounded, the kernel's is). `goal_flags_fused` is the decision part of `CrowdSim._update_goals`:
which humans arrived (``|pos - goal| < radius``) or reached the periodic tick, the two coins of
``uniform(key, (2, N), dtype, TAG["goal_coin"], step)`` (the same counter-based draws, on the dtype's
grid), the reset timer and the flags of the humans whose goal is re-drawn. The torch code stays the
reference (and the CUDA path); tests/test_step_numba.py holds the two against each other.
Compiled on first use and cached beside this file (``cache=True``).
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from navidiff.sim.rng import TAG, njit
from navidiff.sim.scenarios_numba import as_numpy, available, numba  # numba or None; CPU tensors as arrays

__all__ = ["available", "goal_flags_fused", "swept_distance_fused"]


if numba is not None:
    from navidiff.sim.rng import _fold_nb, _u_nb

    @njit
    def _swept_kernel(rp, rv, rr, pos, vel, radius, mask, dt, tiny, zero, inf):  # pragma: no cover - compiled
        b_n, n = mask.shape
        out = np.empty(b_n, dtype=pos.dtype)
        for b in range(b_n):
            best = inf
            for i in range(n):
                if not mask[b, i]:
                    continue
                dx, dy = pos[b, i, 0] - rp[b, 0], pos[b, i, 1] - rp[b, 1]
                wx, wy = vel[b, i, 0] - rv[b, 0], vel[b, i, 1] - rv[b, 1]
                dw = dx * wx + dy * wy
                ww = wx * wx + wy * wy
                t = -dw / max(ww, tiny)
                t = min(max(t, zero), dt)
                cx, cy = dx + wx * t, dy + wy * t
                d = math.sqrt(cx * cx + cy * cy) - radius[b, i] - rr[b]
                if d < best:
                    best = d
            out[b] = best
        return out

    @njit
    def _goal_flags_kernel(key, step, pos, goal, radius, mask, is_static, timer, end_prob, use_end,
                           tick_at, periodic_prob, use_periodic, tag, wide, zero):  # pragma: no cover - compiled
        b_n, n = mask.shape
        which = np.zeros((b_n, n), dtype=np.bool_)
        new_timer = timer.copy()
        ctr = np.zeros(2, dtype=np.int64)
        count = 0
        for b in range(b_n):
            tick = use_periodic and timer[b] >= tick_at
            if tick:
                new_timer[b] = zero
            k = 0
            drawn = False
            for i in range(n):
                if not mask[b, i] or is_static[b, i]:
                    continue
                arrived = False
                if use_end:
                    gx, gy = pos[b, i, 0] - goal[b, i, 0], pos[b, i, 1] - goal[b, i, 1]
                    arrived = math.sqrt(gx * gx + gy * gy) < radius[b, i]
                if not (arrived or tick):
                    continue
                if not drawn:
                    ctr[0], ctr[1] = tag, step[b]
                    k = _fold_nb(key[b], ctr)
                    drawn = True
                if arrived and _u_nb(k, i, wide) < end_prob or tick and _u_nb(k, n + i, wide) < periodic_prob:
                    which[b, i] = True
                    count += 1
        return which, new_timer, count


def swept_distance_fused(robot_pos: Tensor, robot_vel: Tensor, robot_radius: Tensor, pos: Tensor, vel: Tensor,
                         radius: Tensor, mask: Tensor, dt: float) -> Tensor:
    """`collision.swept_distance` on CPU tensors in one pass -> (B,) in ``pos``'s dtype (+inf without agents)."""
    kind = np.float32 if pos.dtype == torch.float32 else np.float64
    out = _swept_kernel(*map(as_numpy, (robot_pos, robot_vel, robot_radius, pos, vel, radius, mask)),
                        kind(dt), kind(torch.finfo(pos.dtype).tiny), kind(0.0), kind(math.inf))
    return torch.from_numpy(out)


def goal_flags_fused(key: Tensor, step: Tensor, pos: Tensor, goal: Tensor, radius: Tensor, mask: Tensor,
                     is_static: Tensor, timer: Tensor, cfg, dt: float) -> tuple[Tensor, Tensor, int]:
    """The goal-change decisions of `CrowdSim._update_goals` -> which (B, N) bool, the timer (B,) after the
    periodic reset, and how many humans are flagged."""
    kind = np.float32 if pos.dtype == torch.float32 else np.float64
    use_end = cfg.end_goal_change_prob > 0
    use_periodic = cfg.goal_change_interval > 0 and cfg.goal_change_prob > 0
    # as the torch code: the tick threshold (half a step of tolerance) and the coins' probabilities are Python
    # floats compared with tensors of the state's dtype, i.e. rounded to that dtype
    tick_at = kind(cfg.goal_change_interval - 0.5 * dt)
    which, new_timer, count = _goal_flags_kernel(
        *map(as_numpy, (key, step.to(torch.int64), pos, goal, radius, mask, is_static, timer)),
        kind(cfg.end_goal_change_prob), use_end, tick_at, kind(cfg.goal_change_prob), use_periodic,
        int(TAG["goal_coin"]), pos.dtype == torch.float64, kind(0.0))
    return torch.from_numpy(which), torch.from_numpy(new_timer), int(count)
