"""Batched ORCA (optimal reciprocal collision avoidance), faithful to RVO2's agent update.

One call computes, for every agent of every env at once, the velocity RVO2's
``Agent::computeNewVelocity`` would return: ORCA half-planes from the nearest neighbours
(cut-off circle, legs, or the already-colliding branch that uses ``1/dt``), then the incremental
2-D linear program with the max-speed circle and, when that is infeasible, the 3-D fallback that
minimises the largest penetration. RVO2 runs its programs one agent at a time; here the ``M = B*N``
agents are the vectorised dimension and only the loops over constraints (at most
``max_neighbors``) remain in Python. Polygonal obstacles are not modelled: static obstacles are
agents with zero speed.

Backends (``backend=``, the env's ``env.orca.backend``): ``torch`` is this file, the reference;
``numba`` is the fused CPU kernel of `navidiff.sim.orca_numba` (the same algorithm one agent at a
time, equal to this path to float rounding); ``auto`` picks ``numba`` for CPU tensors when numba
imports, else ``torch`` (GPU tensors).

Layout: constraint lines are stored "structure of arrays", as four ``(K, M)`` tensors
(direction x/y, point x/y) plus a float 0/1 activity mask, so that per-line slices are contiguous
and reductions over lines run along dim 0. Branches are blended with 0/1 float masks
through ``torch.lerp`` (exact for 0/1 weights) because boolean ``torch.where`` is several times
slower than arithmetic on CPU. The incremental programs only solve the 1-D sub-problem for the
agents whose current result violates the line at hand (gathered rows), which in crowds is a
shrinking minority after the first few lines.
"""
from __future__ import annotations

import torch
from torch import Tensor

from navidiff.sim.config import ORCA_BACKENDS

RVO_EPSILON = 1e-5  # RVO2's threshold for (almost) parallel lines
_BIG = 1e30  # stands in for +inf in masked min/max (finite so that 0/1 blends stay exact)


class Lines:
    """ORCA half-planes: the permitted side lies left of direction ``d`` through point ``p``.

    Stored as one ``(5, K, M)`` tensor (dx, dy, px, py, act) so that gathering the lines of a
    subset of agents is a single ``index_select``; ``act`` is a float 0/1 "the line exists".
    """

    def __init__(self, data: Tensor) -> None:
        self.data = data
        self._by_agent: Tensor | None = None  # (M, 5, K) copy: gathering whole rows is fast

    @classmethod
    def stack(cls, dx: Tensor, dy: Tensor, px: Tensor, py: Tensor, act: Tensor) -> "Lines":
        return cls(torch.stack((dx, dy, px, py, act)))

    dx = property(lambda self: self.data[0])
    dy = property(lambda self: self.data[1])
    px = property(lambda self: self.data[2])
    py = property(lambda self: self.data[3])
    act = property(lambda self: self.data[4])

    def take(self, rows: Tensor, n_lines: int | None = None) -> "Lines":
        """The lines of agents ``rows``, keeping only the first ``n_lines`` lines if given."""
        if self._by_agent is None:
            self._by_agent = self.data.permute(2, 0, 1).contiguous()
        sub = self._by_agent.index_select(0, rows)[:, :, :n_lines]
        return Lines(sub.permute(1, 2, 0).contiguous())


def _gather(x: Tensor, flat_idx: Tensor) -> Tensor:
    """``x[flat_idx]`` for a 1-D ``x`` and an index of any shape (``index_select`` is faster)."""
    return x.index_select(0, flat_idx.reshape(-1)).view(flat_idx.shape)


def _blend(m: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """``a`` where the 0/1 float mask ``m`` is 1, else ``b``; bit-exact.

    ``torch.lerp`` computes ``end - (end - start) * (1 - w)`` for ``w >= 0.5``, so a 0/1 weight
    returns either input unchanged, in one fused op (far cheaper than boolean ``where``).
    """
    return torch.lerp(b, a, m)


def orca_neighbours(
    positions: Tensor, mask: Tensor, *, neighbor_dist: float, max_neighbors: int
) -> tuple[Tensor, Tensor]:
    """Each agent's neighbours, nearest first, as RVO2's k-d tree query returns them.

    Args:
        positions: (B, N, 2).
        mask: (B, N) bool, real agents.
        neighbor_dist: only agents with squared distance strictly below ``neighbor_dist**2`` count.
        max_neighbors: at most this many nearest neighbours; ``-1`` keeps all.

    Returns:
        ``idx`` (B, N, K) long and ``valid`` (B, N, K) bool with ``K = min(max_neighbors, N - 1)``;
        valid neighbours form a prefix of the K slots.
    """
    n = positions.shape[-2]
    k = n - 1 if max_neighbors < 0 else min(max_neighbors, n - 1)
    rel = positions.unsqueeze(-3) - positions.unsqueeze(-2)  # (B, N, N, 2): p_j - p_i
    dist_sq = rel.square().sum(-1)
    eye = torch.eye(n, dtype=torch.bool, device=positions.device)
    ok = mask.unsqueeze(-1) & mask.unsqueeze(-2) & ~eye & (dist_sq < neighbor_dist**2)
    dist_sq = dist_sq.masked_fill(~ok, float("inf"))
    if k <= 0:
        empty = torch.zeros(positions.shape[:-1] + (0,), dtype=torch.long, device=positions.device)
        return empty, empty.bool()
    d_sorted, idx = torch.sort(dist_sq, dim=-1)  # a full sort of N is cheaper than topk here
    return idx[..., :k], torch.isfinite(d_sorted[..., :k])


def orca_lines(
    positions: Tensor,
    velocities: Tensor,
    radius: Tensor,
    idx: Tensor,
    valid: Tensor,
    *,
    time_horizon: float,
    dt: float,
) -> Lines:
    """ORCA half-planes of every agent against its neighbours, in neighbour order.

    Args:
        positions, velocities: (B, N, 2); radius: (B, N); idx, valid: (B, N, K) from
        :func:`orca_neighbours`.

    Returns:
        :class:`Lines` with ``(K, B*N)`` tensors.
    """
    b, n, k = idx.shape
    m = b * n
    offs = (torch.arange(b, device=idx.device) * n).view(b, 1, 1)
    flat = (idx + offs).permute(2, 0, 1).reshape(k, m)  # (K, M) global index of each neighbour
    pos_f, vel_f, rad_f = positions.reshape(m, 2), velocities.reshape(m, 2), radius.reshape(m)
    own_px, own_py = pos_f[:, 0].contiguous(), pos_f[:, 1].contiguous()
    own_vx, own_vy = vel_f[:, 0].contiguous(), vel_f[:, 1].contiguous()
    rpx = _gather(own_px, flat) - own_px
    rpy = _gather(own_py, flat) - own_py
    rvx = own_vx - _gather(own_vx, flat)
    rvy = own_vy - _gather(own_vy, flat)
    comb_r = rad_f + _gather(rad_f, flat)
    comb_sq = comb_r * comb_r
    dist_sq = rpx * rpx + rpy * rpy
    inv_tau, inv_dt = 1.0 / time_horizon, 1.0 / dt
    tiny = torch.finfo(positions.dtype).tiny

    # No collision: the velocity obstacle truncated at the time horizon.
    wx, wy = rvx - inv_tau * rpx, rvy - inv_tau * rpy
    w_sq = wx * wx + wy * wy
    dot1 = wx * rpx + wy * rpy
    circ = ((dot1 < 0) & (dot1 * dot1 > comb_sq * w_sq)).to(positions.dtype)
    w_len = w_sq.sqrt().clamp_min(tiny)
    uwx, uwy = wx / w_len, wy / w_len
    s = comb_r * inv_tau - w_len
    # Legs of the cone, left or right by the side of w.
    leg = (dist_sq - comb_sq).clamp_min(0.0).sqrt()
    inv_d = 1.0 / dist_sq.clamp_min(tiny)
    # Left leg when w lies left of the relative position, else right leg; the right leg's
    # direction is the left formula with -leg (bit-identical to RVO2's separate expression).
    sleg = leg * (2.0 * ((rpx * wy - rpy * wx) > 0).to(positions.dtype) - 1.0)
    ldx = (rpx * sleg - rpy * comb_r) * inv_d
    ldy = (rpx * comb_r + rpy * sleg) * inv_d
    proj = rvx * ldx + rvy * ldy
    nc_dx, nc_dy = _blend(circ, uwy, ldx), _blend(circ, -uwx, ldy)
    nc_ux, nc_uy = _blend(circ, s * uwx, proj * ldx - rvx), _blend(circ, s * uwy, proj * ldy - rvy)

    # Already colliding: the cut-off circle of one time step, which resolves the overlap in a step.
    cx, cy = rvx - inv_dt * rpx, rvy - inv_dt * rpy
    c_len = (cx * cx + cy * cy).sqrt().clamp_min(tiny)
    ucx, ucy = cx / c_len, cy / c_len
    sc = comb_r * inv_dt - c_len
    coll = (dist_sq <= comb_sq).to(positions.dtype)

    act = valid.permute(2, 0, 1).reshape(k, m).to(positions.dtype)
    dx = _blend(coll, ucy, nc_dx) * act
    dy = _blend(coll, -ucx, nc_dy) * act
    px = (own_vx + 0.5 * _blend(coll, sc * ucx, nc_ux)) * act
    py = (own_vy + 0.5 * _blend(coll, sc * ucy, nc_uy)) * act
    return Lines.stack(dx, dy, px, py, act)


def _lp1(
    ln: Lines, i: int, radius: Tensor, ox: Tensor, oy: Tensor, direction_opt: bool
) -> tuple[Tensor, Tensor, Tensor]:
    """Optimum on line ``i`` subject to the active lines before it and the speed circle.

    Shapes: lines (K, R), radius/ox/oy (R,). Returns ``ok`` (R,) float 0/1 and the candidate
    ``(x, y)`` (R,), meaningful where ``ok``.
    """
    dix, diy, pix, piy = ln.dx[i], ln.dy[i], ln.px[i], ln.py[i]
    dot = pix * dix + piy * diy
    disc = dot * dot + radius * radius - (pix * pix + piy * piy)
    sq = disc.clamp_min(0.0).sqrt()
    t_left, t_right = -dot - sq, -dot + sq
    ok = disc >= 0
    if i > 0:
        dx, dy, px, py, act = ln.dx[:i], ln.dy[:i], ln.px[:i], ln.py[:i], ln.act[:i]
        denom = dix * dy - diy * dx  # (i, R)
        numer = dx * (piy - py) - dy * (pix - px)
        par = (denom.abs() <= RVO_EPSILON).to(denom.dtype)
        act_np = act * (1.0 - par)
        ok = ok & ((act * par * (numer < 0).to(denom.dtype)).amax(0) == 0)
        t = numer / (denom + par)  # parallel slots are masked out below, any finite value will do
        right = act_np * (denom >= 0).to(denom.dtype)
        left = act_np - right
        t_right = torch.minimum(t_right, (t * right + _BIG * (1.0 - right)).amin(0))
        t_left = torch.maximum(t_left, (t * left - _BIG * (1.0 - left)).amax(0))
    ok = ok & (t_left <= t_right)
    if direction_opt:
        t_star = torch.where(ox * dix + oy * diy > 0, t_right, t_left)
    else:
        t_star = torch.minimum(torch.maximum(dix * (ox - pix) + diy * (oy - piy), t_left), t_right)
    return ok, pix + t_star * dix, piy + t_star * diy


def _lp2(
    ln: Lines, radius: Tensor, ox: Tensor, oy: Tensor, direction_opt: bool, n_lines: int
) -> tuple[Tensor, Tensor, Tensor]:
    """RVO2's incremental 2-D program over the active lines, in index order.

    Returns the result ``(x, y)`` (R,) and ``fail_line`` (R,) long: the first line whose 1-D
    program was infeasible, or ``K`` when every constraint holds. On failure the result is the
    value reached before the failing line, as RVO2 leaves it.
    """
    k, r = ln.act.shape
    if direction_opt:
        rx, ry = ox * radius, oy * radius
    else:
        speed_sq = ox * ox + oy * oy
        scale = torch.where(speed_sq > radius * radius, radius / speed_sq.sqrt().clamp_min(1e-30), 1.0)
        rx, ry = ox * scale, oy * scale
    fail_line = torch.full((r,), k, dtype=torch.long, device=ox.device)
    running = torch.ones(r, dtype=torch.bool, device=ox.device)
    for i in range(n_lines):
        viol = running & (ln.act[i] > 0) & (ln.dx[i] * (ln.py[i] - ry) - ln.dy[i] * (ln.px[i] - rx) > 0)
        rows = viol.nonzero().squeeze(-1)
        if rows.numel() == 0:
            continue
        sel = lambda x: x.index_select(0, rows)  # noqa: E731
        ok, cx, cy = _lp1(ln.take(rows, i + 1), i, sel(radius), sel(ox), sel(oy), direction_opt)
        okf = ok.to(cx.dtype)
        rx = rx.index_copy(0, rows, torch.lerp(sel(rx), cx, okf))
        ry = ry.index_copy(0, rows, torch.lerp(sel(ry), cy, okf))
        failed = rows[~ok]
        if failed.numel():
            fail_line = fail_line.index_fill(0, failed, i)
            running = running.index_fill(0, failed, False)
    return rx, ry, fail_line


def _lp3(ln: Lines, begin: Tensor, radius: Tensor, rx: Tensor, ry: Tensor) -> tuple[Tensor, Tensor]:
    """RVO2's 3-D fallback: the velocity that least penetrates the violated half-planes.

    RVO2 walks the lines from ``begin`` on; whenever the current result penetrates line ``i``
    deeper than the running ``distance``, it replaces the result by the solution of a 2-D program
    on the lines ``j < i`` projected onto line ``i`` (solved here for those agents only).

    Shapes: lines (K, S), begin/radius/rx/ry (S,).
    """
    k, _ = ln.act.shape
    distance = torch.zeros_like(rx)
    line_ids = torch.arange(k, device=rx.device).unsqueeze(-1)
    for i in range(int(begin.min()), k):
        dist_i = ln.dx[i] * (ln.py[i] - ry) - ln.dy[i] * (ln.px[i] - rx)
        visit = (ln.act[i] > 0) & (begin <= i) & (dist_i > distance)
        rows = visit.nonzero().squeeze(-1)
        if rows.numel() == 0:
            continue
        sub = ln.take(rows, i + 1)  # lines 0..i of the visited agents
        dix, diy, pix, piy = sub.dx[i], sub.dy[i], sub.px[i], sub.py[i]
        det_ij = dix * sub.dy - diy * sub.dx  # (i + 1, R)
        par = (det_ij.abs() <= RVO_EPSILON).to(det_ij.dtype)
        same_way = ((dix * sub.dx + diy * sub.dy) > 0).to(det_ij.dtype)
        keep = sub.act * (line_ids[: i + 1] < i).to(det_ij.dtype) * (1.0 - par * same_way)
        tcoef = (sub.dx * (piy - sub.py) - sub.dy * (pix - sub.px)) / (det_ij + par)
        qx = _blend(par, 0.5 * (pix + sub.px), pix + tcoef * dix)
        qy = _blend(par, 0.5 * (piy + sub.py), piy + tcoef * diy)
        ex, ey = sub.dx - dix, sub.dy - diy
        e_len = (ex * ex + ey * ey).sqrt().clamp_min(1e-30)
        proj = Lines.stack(ex / e_len * keep, ey / e_len * keep, qx * keep, qy * keep, keep)
        nx, ny, fail = _lp2(proj, radius.index_select(0, rows), -diy, dix, True, n_lines=i)
        # A failed projected program "should in principle not happen"; RVO2 then keeps its result.
        okf = (fail > i).to(rx.dtype)
        nx = torch.lerp(rx.index_select(0, rows), nx, okf)
        ny = torch.lerp(ry.index_select(0, rows), ny, okf)
        rx, ry = rx.index_copy(0, rows, nx), ry.index_copy(0, rows, ny)
        distance = distance.index_copy(0, rows, dix * (piy - ny) - diy * (pix - nx))
    return rx, ry


def resolve_backend(backend: str, device: torch.device | str, field: str = "env.orca.backend") -> str:
    """The backend that runs for ``backend`` on ``device``: ``auto`` -> ``numba`` on CPU if it imports.

    Raises a ValueError naming ``field`` for an unknown backend, ``numba`` on a non-CPU device, or
    ``numba`` where the package is missing.
    """
    from navidiff.sim import orca_numba

    if backend not in ORCA_BACKENDS:
        raise ValueError(f"{field}={backend!r}: expected one of {', '.join(ORCA_BACKENDS)}")
    cpu = torch.device(device).type == "cpu"
    if backend == "auto":
        return "numba" if cpu and orca_numba.available() else "torch"
    if backend == "numba" and not cpu:
        raise ValueError(f"{field}='numba': the fused kernel runs on CPU only, the device is {device}; "
                         "use 'torch' or 'auto' on a GPU")
    if backend == "numba" and not orca_numba.available():
        raise ValueError(f"{field}='numba': the numba package is not installed (pip install numba==0.68.1); "
                         "use 'torch' or 'auto'")
    return backend


def orca_step(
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
    backend: str = "torch",
) -> Tensor:
    """New ORCA velocity of every agent, as one RVO2 ``doStep`` computes it.

    Args:
        positions, velocities, pref_velocities: (B, N, 2).
        radius: (B, N), already inflated as RVO2 receives it.
        max_speed: (B, N).
        mask: (B, N) bool; padded agents are ignored and get zero velocity.
        neighbor_dist, max_neighbors, time_horizon, dt: RVO2's agent and simulator parameters
            (``max_neighbors=-1``: all agents).
        backend: ``torch`` (this implementation), ``numba`` (the fused CPU kernel) or ``auto``
            (see the module docstring).

    Returns:
        new_velocities: (B, N, 2), same dtype and device as ``positions``.
    """
    if backend != "torch" and resolve_backend(backend, positions.device, "backend") == "numba":
        from navidiff.sim.orca_numba import orca_step_numba

        return orca_step_numba(positions, velocities, pref_velocities, radius, max_speed, mask,
                               neighbor_dist=neighbor_dist, max_neighbors=max_neighbors,
                               time_horizon=time_horizon, dt=dt)
    b, n, _ = positions.shape
    m = b * n
    idx, valid = orca_neighbours(positions, mask, neighbor_dist=neighbor_dist, max_neighbors=max_neighbors)
    k = idx.shape[-1]
    r = max_speed.reshape(m)
    ox, oy = pref_velocities[..., 0].reshape(m), pref_velocities[..., 1].reshape(m)
    if k == 0:
        rx, ry, _ = _lp2(Lines(ox.new_zeros(5, 0, m)), r, ox, oy, False, 0)
    else:
        ln = orca_lines(positions, velocities, radius, idx, valid, time_horizon=time_horizon, dt=dt)
        n_lines = int(valid.sum(-1).max()) if m else 0
        rx, ry, fail_line = _lp2(ln, r, ox, oy, False, n_lines)
        failed = fail_line < k
        if bool(failed.any()):
            rows = failed.nonzero().squeeze(-1)
            fx, fy = _lp3(ln.take(rows), fail_line[rows], r[rows], rx[rows], ry[rows])
            rx, ry = rx.index_copy(0, rows, fx), ry.index_copy(0, rows, fy)
    out = torch.stack((rx, ry), -1).reshape(b, n, 2)
    return torch.where(mask.unsqueeze(-1), out, torch.zeros_like(out))
