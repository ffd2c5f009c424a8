"""Fused ORCA step on CPU: the same numbers as `navidiff.sim.orca.orca_step`, one compiled loop per agent.

The torch implementation (`navidiff.sim.orca`) vectorises over the ``M = B*N`` agents and pays a few
thousand small tensor ops per step, whatever the batch; this one is a Numba kernel that walks the
agents one after the other exactly as RVO2's ``Agent::computeNewVelocity`` does (neighbour query,
ORCA lines, the 2-D program, the 3-D fallback only for the agents whose 2-D program failed), so its
cost is proportional to the work. Every arithmetic expression is written in the order the torch
path evaluates it, in the input's dtype (the constants enter through one array of that dtype, never
as Python floats, which would promote float32 to float64), without fast-math. The paths still differ
at rounding level: torch's CPU ``sqrt`` is not correctly rounded and this kernel's is (RVO2's C++ is
too); measured ~1e-13 in float64, ulp-level in float32 except ill-conditioned programs
(tests/test_orca_numba.py, docs/simulator.md).

Compilation: the kernel is compiled on first use per dtype (a few seconds) and cached on disk next
to this file (``numba`` ``cache=True``; ``NUMBA_CACHE_DIR`` moves it), so later processes load it in
well under a second.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from navidiff.sim.orca import RVO_EPSILON
from navidiff.sim.rng import njit

try:  # numba is a dependency; the guard lets the torch path work in an environment without it
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None

_C_HALF, _C_EPS, _C_TINY, _C_SMALL, _C_INV_TAU, _C_INV_DT, _C_ND2, _C_ZERO, _C_ONE = range(9)


def available() -> bool:
    """Whether the fused CPU backend can run here (numba importable)."""
    return numba is not None


def _constants(dtype: np.dtype, time_horizon: float, dt: float, neighbor_dist: float) -> np.ndarray:
    return np.array(
        [0.5, RVO_EPSILON, np.finfo(dtype).tiny, 1e-30, 1.0 / time_horizon, 1.0 / dt,
         neighbor_dist**2, 0.0, 1.0],
        dtype=dtype,
    )


def _jit(fn):
    return njit(fn) if numba is not None else fn


@_jit
def _lp1(ldx, ldy, lpx, lpy, i, radius, ox, oy, direction_opt, c):
    """1-D program on line i against lines 0..i-1 and the speed circle -> (ok, x, y)."""
    dix, diy, pix, piy = ldx[i], ldy[i], lpx[i], lpy[i]
    dot = pix * dix + piy * diy
    disc = dot * dot + radius * radius - (pix * pix + piy * piy)
    if disc < c[_C_ZERO]:
        return False, c[_C_ZERO], c[_C_ZERO]
    sq = np.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for j in range(i):
        denom = dix * ldy[j] - diy * ldx[j]
        numer = ldx[j] * (piy - lpy[j]) - ldy[j] * (pix - lpx[j])
        if abs(denom) <= c[_C_EPS]:
            if numer < c[_C_ZERO]:
                return False, c[_C_ZERO], c[_C_ZERO]
            continue
        t = numer / denom
        if denom >= c[_C_ZERO]:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
    if not t_left <= t_right:
        return False, c[_C_ZERO], c[_C_ZERO]
    if direction_opt:
        t_star = t_right if ox * dix + oy * diy > c[_C_ZERO] else t_left
    else:
        t_star = min(max(dix * (ox - pix) + diy * (oy - piy), t_left), t_right)
    return True, pix + t_star * dix, piy + t_star * diy


@_jit
def _lp2(ldx, ldy, lpx, lpy, n, radius, ox, oy, direction_opt, c):
    """Incremental 2-D program over lines 0..n-1 -> (x, y, fail) with fail = n when feasible."""
    if direction_opt:
        rx, ry = ox * radius, oy * radius
    else:
        speed_sq = ox * ox + oy * oy
        if speed_sq > radius * radius:
            scale = radius / max(np.sqrt(speed_sq), c[_C_SMALL])
            rx, ry = ox * scale, oy * scale
        else:
            rx, ry = ox, oy
    for i in range(n):
        if ldx[i] * (lpy[i] - ry) - ldy[i] * (lpx[i] - rx) > c[_C_ZERO]:
            ok, cx, cy = _lp1(ldx, ldy, lpx, lpy, i, radius, ox, oy, direction_opt, c)
            if not ok:
                return rx, ry, i
            rx, ry = cx, cy
    return rx, ry, n


@_jit
def _lp3(ldx, ldy, lpx, lpy, n, begin, radius, rx, ry, pdx, pdy, ppx, ppy, c):
    """3-D fallback from line ``begin`` on: the velocity that least penetrates the lines -> (x, y)."""
    distance = c[_C_ZERO]
    for i in range(begin, n):
        if ldx[i] * (lpy[i] - ry) - ldy[i] * (lpx[i] - rx) > distance:
            dix, diy, pix, piy = ldx[i], ldy[i], lpx[i], lpy[i]
            m = 0
            for j in range(i):
                det = dix * ldy[j] - diy * ldx[j]
                if abs(det) <= c[_C_EPS]:
                    if dix * ldx[j] + diy * ldy[j] > c[_C_ZERO]:
                        continue  # same direction: line j is implied by line i
                    qx = c[_C_HALF] * (pix + lpx[j])
                    qy = c[_C_HALF] * (piy + lpy[j])
                else:
                    tcoef = (ldx[j] * (piy - lpy[j]) - ldy[j] * (pix - lpx[j])) / det
                    qx = pix + tcoef * dix
                    qy = piy + tcoef * diy
                ex, ey = ldx[j] - dix, ldy[j] - diy
                e_len = max(np.sqrt(ex * ex + ey * ey), c[_C_SMALL])
                pdx[m], pdy[m], ppx[m], ppy[m] = ex / e_len, ey / e_len, qx, qy
                m += 1
            nx, ny, fail = _lp2(pdx, pdy, ppx, ppy, m, radius, -diy, dix, True, c)
            if fail >= m:  # a failed projected program "should not happen"; RVO2 keeps its result
                rx, ry = nx, ny
            distance = dix * (piy - ry) - diy * (pix - rx)
    return rx, ry


@_jit
def _orca_kernel(pos, vel, pref, rad, pad, vmax, mask, moving, from_goal, max_neighbors, c, out):
    """pos, vel (B, N, 2), rad, vmax, mask (B, N) -> out (B, H, 2) for agents 0..H-1 (H <= N), all one dtype.

    The velocity of agent a < H is computed when ``moving[a]`` (B, H), else it is zero; radii are ``rad + pad``
    (pad added in the arrays' dtype, as the torch path adds it); ``pref`` (B, H, 2) holds the preferred
    velocities, or with ``from_goal`` the goals, the preferred velocity then d / max(|d|, 1) with d = goal - pos.
    """
    b_size, n_out = moving.shape
    n = mask.shape[1]
    k_max = n - 1 if max_neighbors < 0 else min(max_neighbors, n - 1)
    cap = max(k_max, 1)
    nb_d = np.empty(n, dtype=pos.dtype)
    nb_i = np.empty(n, dtype=np.int64)
    ldx, ldy = np.empty(cap, dtype=pos.dtype), np.empty(cap, dtype=pos.dtype)
    lpx, lpy = np.empty(cap, dtype=pos.dtype), np.empty(cap, dtype=pos.dtype)
    pdx, pdy = np.empty(cap, dtype=pos.dtype), np.empty(cap, dtype=pos.dtype)
    ppx, ppy = np.empty(cap, dtype=pos.dtype), np.empty(cap, dtype=pos.dtype)
    half, tiny = c[_C_HALF], c[_C_TINY]
    inv_tau, inv_dt, nd2 = c[_C_INV_TAU], c[_C_INV_DT], c[_C_ND2]
    for b in range(b_size):
        for a in range(n_out):
            if not moving[b, a]:
                out[b, a, 0] = c[_C_ZERO]
                out[b, a, 1] = c[_C_ZERO]
                continue
            own_px, own_py = pos[b, a, 0], pos[b, a, 1]
            own_vx, own_vy = vel[b, a, 0], vel[b, a, 1]
            own_r = rad[b, a] + pad
            # neighbours strictly inside neighbor_dist, nearest first (insertion keeps index order on ties)
            cnt = 0
            if k_max > 0:
                for j in range(n):
                    if j == a or not mask[b, j]:
                        continue
                    rx_, ry_ = pos[b, j, 0] - own_px, pos[b, j, 1] - own_py
                    d = rx_ * rx_ + ry_ * ry_
                    if not d < nd2:
                        continue
                    p = cnt
                    while p > 0 and nb_d[p - 1] > d:
                        nb_d[p], nb_i[p] = nb_d[p - 1], nb_i[p - 1]
                        p -= 1
                    nb_d[p], nb_i[p] = d, j
                    cnt += 1
                cnt = min(cnt, k_max)
            for q in range(cnt):
                j = nb_i[q]
                rpx, rpy = pos[b, j, 0] - own_px, pos[b, j, 1] - own_py
                rvx, rvy = own_vx - vel[b, j, 0], own_vy - vel[b, j, 1]
                comb_r = own_r + (rad[b, j] + pad)
                comb_sq = comb_r * comb_r
                dist_sq = rpx * rpx + rpy * rpy
                if dist_sq <= comb_sq:  # already colliding: resolve within one time step
                    cx, cy = rvx - inv_dt * rpx, rvy - inv_dt * rpy
                    c_len = max(np.sqrt(cx * cx + cy * cy), tiny)
                    ucx, ucy = cx / c_len, cy / c_len
                    sc = comb_r * inv_dt - c_len
                    dx, dy, ux, uy = ucy, -ucx, sc * ucx, sc * ucy
                else:
                    wx, wy = rvx - inv_tau * rpx, rvy - inv_tau * rpy
                    w_sq = wx * wx + wy * wy
                    dot1 = wx * rpx + wy * rpy
                    if dot1 < c[_C_ZERO] and dot1 * dot1 > comb_sq * w_sq:  # cut-off circle
                        w_len = max(np.sqrt(w_sq), tiny)
                        uwx, uwy = wx / w_len, wy / w_len
                        s = comb_r * inv_tau - w_len
                        dx, dy, ux, uy = uwy, -uwx, s * uwx, s * uwy
                    else:  # a leg of the cone
                        leg = np.sqrt(max(dist_sq - comb_sq, c[_C_ZERO]))
                        inv_d = c[_C_ONE] / max(dist_sq, tiny)
                        sleg = leg if rpx * wy - rpy * wx > c[_C_ZERO] else -leg
                        dx = (rpx * sleg - rpy * comb_r) * inv_d
                        dy = (rpx * comb_r + rpy * sleg) * inv_d
                        proj = rvx * dx + rvy * dy
                        ux, uy = proj * dx - rvx, proj * dy - rvy
                ldx[q], ldy[q] = dx, dy
                lpx[q], lpy[q] = own_vx + half * ux, own_vy + half * uy
            r = vmax[b, a]
            ox, oy = pref[b, a, 0], pref[b, a, 1]
            if from_goal:  # d / max(|d|, 1), as CrowdSim.human_velocities computes it
                ox, oy = ox - own_px, oy - own_py
                norm = max(np.sqrt(ox * ox + oy * oy), c[_C_ONE])
                ox, oy = ox / norm, oy / norm
            rx, ry, fail = _lp2(ldx, ldy, lpx, lpy, cnt, r, ox, oy, False, c)
            if fail < cnt:
                rx, ry = _lp3(ldx, ldy, lpx, lpy, cnt, fail, r, rx, ry, pdx, pdy, ppx, ppy, c)
            out[b, a, 0] = rx
            out[b, a, 1] = ry


def orca_step_numba(
    positions: Tensor,
    velocities: Tensor,
    pref_velocities: Tensor,
    radius: Tensor,
    max_speed: Tensor,
    mask: Tensor,
    *,
    neighbor_dist: float,
    max_neighbors: int,
    time_horizon: float,
    dt: float,
) -> Tensor:
    """`navidiff.sim.orca.orca_step` on CPU tensors through the fused kernel (same arguments, same result).

    Reached through ``orca_step(..., backend=...)``, whose `resolve_backend` has already refused a
    missing numba or a non-CPU device with a message naming the field.
    """
    mask = mask.to(torch.bool)
    return _run_kernel(positions, velocities, pref_velocities, radius, 0.0, max_speed, mask, mask, False,
                       neighbor_dist, max_neighbors, time_horizon, dt)


def crowd_velocities_numba(pos: Tensor, vel: Tensor, goal: Tensor, radius: Tensor, pad: float, max_speed: Tensor,
                           mask: Tensor, moving: Tensor, *, neighbor_dist: float, max_neighbors: int,
                           time_horizon: float, dt: float) -> Tensor:
    """New velocities of the H humans in one kernel call: what `CrowdSim.human_velocities` computes with torch
    ops around `orca_step` (preferred velocities towards ``goal`` (B, H, 2), radii ``radius + pad``, zero for
    the agents not ``moving`` (B, H)). ``pos``, ``vel``, ``radius``, ``max_speed``, ``mask`` hold N = H agents,
    or H + 1 with the visible robot appended (its own velocity is not computed). -> (B, H, 2)."""
    return _run_kernel(pos, vel, goal, radius, pad, max_speed, mask, moving, True, neighbor_dist, max_neighbors,
                       time_horizon, dt)


def _run_kernel(pos: Tensor, vel: Tensor, pref: Tensor, radius: Tensor, pad: float, max_speed: Tensor, mask: Tensor,
                moving: Tensor, from_goal: bool, neighbor_dist: float, max_neighbors: int, time_horizon: float,
                dt: float) -> Tensor:
    """`_orca_kernel` on CPU tensors (floats cast to ``pos``'s dtype, the constants and ``pad`` in it) -> the
    velocities (B, H, 2) of the agents of ``moving`` (B, H)."""
    dtype = pos.dtype
    p, v, pr, rad, vmax = (t.detach().to(dtype).contiguous().numpy() for t in (pos, vel, pref, radius, max_speed))
    c = _constants(p.dtype, time_horizon, dt, neighbor_dist)
    out = torch.empty(moving.shape + (2,), dtype=dtype)
    _orca_kernel(p, v, pr, rad, c.dtype.type(pad), vmax, mask.detach().contiguous().numpy(),
                 moving.detach().contiguous().numpy(), from_goal, int(max_neighbors), c, out.numpy())
    return out
