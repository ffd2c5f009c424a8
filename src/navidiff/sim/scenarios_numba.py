"""Fused CPU scenes and goal re-draws: `sample_scene` and `redraw_goals` of `navidiff.sim.scenarios` as Numba kernels.

`sample_scene_fused` places each env's robot, humans and static obstacles with the same draws
(``TAG["attributes"]``, ``"robot"``, ``"side"``, ``"place"``), candidates and rejection rules as the
torch sampler, env by env; a failed placement reports the agent the torch sampler would name.

The torch implementation stays the reference; this one takes the same counter-based draws
(`navidiff.sim.rng`, ``TAG["goal"]``: key, step, human, round, element), the same candidates, the same
clearance rule (``>=``) against the other real agents' positions and start-of-round goals and the robot's
position and goal, the first valid candidate, and the same clash rule between humans of one env in one
round (a proposal loses to any lower-index proposal closer than ``r_i + r_j + clearance``). The
arithmetic runs in float64 (candidates, distances), so in float64 the two paths agree to rounding and in
float32 a candidate on the clearance boundary can rarely be judged differently
(tests/test_scenarios.py). Compiled on first use and cached beside this file (``cache=True``).
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from navidiff.sim.rng import TAG, njit

try:  # numba is a dependency; without it `redraw_goals` keeps the torch path
    import numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    numba = None

__all__ = ["as_numpy", "available", "redraw_goals_fused", "sample_scene_fused", "use_fused"]


def available() -> bool:
    """Whether the fused kernels can run here (numba importable)."""
    return numba is not None


def as_numpy(x: Tensor) -> np.ndarray:
    """A CPU tensor's values as a contiguous NumPy array (no copy when already contiguous), for the kernels."""
    return x.detach().contiguous().numpy()


def use_fused(fused: bool | None, device: torch.device, what: str) -> bool:
    """Whether the fused ``what`` kernels run for tensors on ``device``: None = on CPU when numba is installed;
    True where they cannot run raises, naming the device and numba's state."""
    can = device.type == "cpu" and available()
    if fused and not can:
        raise ValueError(f"fused {what} kernels run on CPU with numba installed (device {device}, numba "
                         f"{'installed' if available() else 'missing'})")
    return can if fused is None else bool(fused)


if numba is not None:
    from navidiff.sim.rng import _fold_nb, _u_nb as _u

    @njit(inline="always")
    def _candidate(k, e0, kind, side, big_r, noise, width, half, wide):  # pragma: no cover - compiled
        """Candidate point from the draws e0, e0 + 1 (, e0 + 2) of folded key k: kind 0 a circle-crossing
        point (`scenarios._circle_points`), 1 a square-crossing point on ``side``, 2 uniform in [-half, half]^2."""
        if kind == 2:
            return half * (2.0 * _u(k, e0, wide) - 1.0), half * (2.0 * _u(k, e0 + 1, wide) - 1.0)
        if kind == 1:
            return _u(k, e0, wide) * (0.5 * width) * side, (_u(k, e0 + 1, wide) - 0.5) * width
        a = 2.0 * math.pi * _u(k, e0, wide)
        return (big_r * math.cos(a) + noise * (2.0 * _u(k, e0 + 1, wide) - 1.0),
                big_r * math.sin(a) + noise * (2.0 * _u(k, e0 + 2, wide) - 1.0))

    @njit
    def _redraw_kernel(key, step, pos, goal, radius, mask, is_static, which, robot, has_robot, square, big_r,
                       noise, width, clearance, robot_r, rounds, cands, tag, wide):  # pragma: no cover
        """The state arrays in their own dtype (read as float64), robot (B, R, 2) float64 -> the goals (B, N, 2)
        in goal's dtype: a copy with the re-drawn rows written (each env's goals held in float64 meanwhile)."""
        b_n, n = mask.shape
        new = goal.copy()
        width_u = 2 if square else 3
        ctr = np.zeros(4, dtype=np.int64)
        prop = np.zeros((n, 2))
        cur = np.zeros((n, 2))  # env b's goals in float64, updated after each round
        rad = np.zeros(n)
        proposed = np.zeros(n, dtype=np.bool_)
        pending = np.zeros(n, dtype=np.bool_)
        for b in range(b_n):
            todo = False
            for i in range(n):
                pending[i] = which[b, i] and mask[b, i] and not is_static[b, i]
                todo = todo or pending[i]
            if not todo:
                continue
            for i in range(n):
                cur[i, 0], cur[i, 1], rad[i] = float(goal[b, i, 0]), float(goal[b, i, 1]), float(radius[b, i])
            for r in range(rounds):
                left = False
                for i in range(n):
                    proposed[i] = False
                    if not pending[i]:
                        continue
                    left = True
                    ctr[0], ctr[1], ctr[2], ctr[3] = tag, step[b], i, r
                    k = _fold_nb(key[b], ctr)
                    side = 1.0 if pos[b, i, 0] < 0 else -1.0
                    for c in range(cands):
                        x, y = _candidate(k, c * width_u, 1 if square else 0, side, big_r, noise, width, 0.0, wide)
                        ok = True
                        for m in range(n):
                            if m == i or not mask[b, m]:
                                continue
                            need = rad[i] + rad[m] + clearance
                            if math.hypot(x - float(pos[b, m, 0]), y - float(pos[b, m, 1])) < need or \
                                    math.hypot(x - cur[m, 0], y - cur[m, 1]) < need:
                                ok = False
                                break
                        if ok and has_robot:
                            need = rad[i] + robot_r + clearance
                            for j in range(robot.shape[1]):
                                if math.hypot(x - robot[b, j, 0], y - robot[b, j, 1]) < need:
                                    ok = False
                        if ok:
                            prop[i, 0], prop[i, 1] = x, y
                            proposed[i] = True
                            break
                if not left:
                    break
                for i in range(n):
                    if not proposed[i]:
                        continue
                    clash = False
                    for j in range(i):
                        if proposed[j] and math.hypot(prop[i, 0] - prop[j, 0], prop[i, 1] - prop[j, 1]) < \
                                rad[i] + rad[j] + clearance:
                            clash = True
                            break
                    if not clash:
                        cur[i, 0], cur[i, 1] = prop[i, 0], prop[i, 1]
                        new[b, i, 0], new[b, i, 1] = prop[i, 0], prop[i, 1]  # rounded to goal's dtype
                        pending[i] = False
        return new


def redraw_goals_fused(key: Tensor, step: Tensor, cfg, pos: Tensor, goal: Tensor, radius: Tensor, mask: Tensor,
                       is_static: Tensor, which: Tensor, robot_pos: Tensor | None, robot_goal: Tensor | None,
                       candidates: int) -> Tensor:
    """`redraw_goals` on CPU tensors through `_redraw_kernel` -> (B, N, 2) in ``goal``'s dtype."""
    robot = [p for p in (robot_pos, robot_goal) if p is not None]
    b = pos.shape[0]
    rob = torch.stack(robot, 1).double() if robot else pos.new_zeros(b, 0, 2, dtype=torch.float64)
    new = _redraw_kernel(
        *map(as_numpy, (key, step.to(torch.int64), pos, goal, radius, mask, is_static, which)), rob.numpy(),
        bool(robot), cfg.scenario == "square_crossing", float(cfg.circle_radius), float(cfg.start_noise),
        float(cfg.square_width), float(cfg.placement_clearance), float(cfg.robot.radius),
        int(cfg.max_placement_rounds), int(candidates), int(TAG["goal"]), pos.dtype == torch.float64)
    return torch.from_numpy(new)


if numba is not None:
    @njit
    def _clear(x, y, r_i, pts, rads, ok_pts, k_n, clearance):  # pragma: no cover - compiled
        for k in range(k_n):
            if ok_pts[k] and math.hypot(x - pts[k, 0], y - pts[k, 1]) < r_i + rads[k] + clearance:
                return False
        return True

    @njit
    def _scene_kernel(key, n_h, n, randomize, r_lo, r_hi, v_lo, v_hi, human_r, human_v, robot_r, square, big_r,
                      noise, width, clearance, rounds, cands, tags, wide):  # pragma: no cover - compiled
        """-> robot (B, 2), pos (B, N, 2), goal (B, N, 2), radius (B, N), v_pref (B, N), failed (B,) agent
        index + 1 (0 = placed) and the failed phase (0 start, 1 goal)."""
        t_side, t_place = tags[2], tags[3]
        ctr = np.zeros(4, dtype=np.int64)
        b_n = key.shape[0]
        robot = np.zeros((b_n, 2))
        pos = np.zeros((b_n, n, 2))
        goal = np.zeros((b_n, n, 2))
        radius = np.zeros((b_n, n))
        v_pref = np.zeros((b_n, n))
        failed = np.zeros(b_n, dtype=np.int64)
        phase_failed = np.zeros(b_n, dtype=np.int64)
        starts = np.zeros((2 * (n + 1), 2))  # rows 0..n: starts (slot 0 the robot), n+1..2n+1: goals
        rads = np.zeros(2 * (n + 1))
        placed = np.zeros(2 * (n + 1), dtype=np.bool_)
        half = big_r - 1.0
        for b in range(b_n):
            ka = _fold_nb(key[b], tags[0:1])
            for i in range(n):
                if randomize:
                    radius[b, i] = r_lo + (r_hi - r_lo) * _u(ka, i, wide)
                    v = v_lo + (v_hi - v_lo) * _u(ka, n + i, wide)
                else:
                    radius[b, i], v = human_r, human_v
                v_pref[b, i] = 0.0 if i >= n_h else v
            kr = _fold_nb(key[b], tags[1:2])
            a = 2.0 * math.pi * _u(kr, 0, wide)
            robot[b, 0], robot[b, 1] = big_r * math.cos(a), big_r * math.sin(a)
            placed[:] = False
            starts[0, 0], starts[0, 1] = robot[b, 0], robot[b, 1]
            starts[n + 1, 0], starts[n + 1, 1] = -robot[b, 0], -robot[b, 1]
            rads[0] = rads[n + 1] = robot_r
            placed[0] = placed[n + 1] = True
            for i in range(n):
                rads[i + 1] = rads[n + 2 + i] = radius[b, i]
            for i in range(n):
                r_i = radius[b, i]
                side = 1.0
                if square and i < n_h:
                    ctr[0], ctr[1] = t_side, i
                    side = -1.0 if _u(_fold_nb(key[b], ctr[:2]), 0, wide) > 0.5 else 1.0
                phases = 2 if (square and i < n_h) else 1
                for ph in range(phases):
                    done = False
                    w_u = 3 if (not square and i < n_h) else 2
                    for r in range(rounds):
                        ctr[0], ctr[1], ctr[2], ctr[3] = t_place, i, ph, r
                        k = _fold_nb(key[b], ctr)
                        kind = 2 if i >= n_h else (1 if square else 0)
                        sd = side if ph == 0 else -side
                        for c in range(cands):
                            x, y = _candidate(k, c * w_u, kind, sd, big_r, noise, width, half, wide)
                            if square and i < n_h:  # starts against starts, goals against goals
                                lo = 0 if ph == 0 else n + 1
                                ok = _clear(x, y, r_i, starts[lo:lo + n + 1], rads[lo:lo + n + 1],
                                            placed[lo:lo + n + 1], n + 1, clearance)
                            else:
                                ok = _clear(x, y, r_i, starts, rads, placed, 2 * (n + 1), clearance)
                            if ok:
                                done = True
                                break
                        if done:
                            break
                    if not done:
                        failed[b], phase_failed[b] = i + 1, ph
                        break
                    if square and i < n_h:
                        row = i + 1 if ph == 0 else n + 2 + i
                        starts[row, 0], starts[row, 1] = x, y
                    elif i >= n_h:
                        starts[i + 1, 0], starts[i + 1, 1] = x, y
                        starts[n + 2 + i, 0], starts[n + 2 + i, 1] = x, y
                    else:
                        starts[i + 1, 0], starts[i + 1, 1] = x, y
                        starts[n + 2 + i, 0], starts[n + 2 + i, 1] = -x, -y
                if failed[b]:
                    break
                placed[i + 1] = placed[n + 2 + i] = True
            for i in range(n):
                pos[b, i, 0], pos[b, i, 1] = starts[i + 1, 0], starts[i + 1, 1]
                goal[b, i, 0], goal[b, i, 1] = starts[n + 2 + i, 0], starts[n + 2 + i, 1]
        return robot, pos, goal, radius, v_pref, failed, phase_failed


def sample_scene_fused(key: Tensor, cfg, dtype: torch.dtype, candidates: int) -> tuple[Tensor, ...]:
    """`_scene_kernel` on the episode keys ``key`` (B,) (CPU): (robot_pos (B, 2), pos, goal (B, N, 2), radius,
    v_pref (B, N)) in ``dtype``, and (failed agent + 1, phase) per env (0: placed)."""
    (r_lo, r_hi), (v_lo, v_hi) = cfg.radius_range, cfg.v_pref_range
    tags = np.array([TAG["attributes"], TAG["robot"], TAG["side"], TAG["place"]], dtype=np.int64)
    out = _scene_kernel(
        key.contiguous().numpy(), int(cfg.num_humans), int(cfg.num_agents), bool(cfg.randomize_attributes),
        float(r_lo), float(r_hi), float(v_lo), float(v_hi), float(cfg.human_radius), float(cfg.human_v_pref),
        float(cfg.robot.radius), cfg.scenario == "square_crossing", float(cfg.circle_radius), float(cfg.start_noise),
        float(cfg.square_width), float(cfg.placement_clearance), int(cfg.max_placement_rounds), int(candidates),
        tags, dtype == torch.float64)
    floats = tuple(torch.from_numpy(x).to(dtype) for x in out[:5])
    return (*floats, torch.from_numpy(out[5]), torch.from_numpy(out[6]))
