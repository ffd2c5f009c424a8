"""Scene sampling with CrowdNav semantics: robot start/goal, human starts/goals, static obstacles.

Every random number is a counter-based draw (`navidiff.sim.rng.uniform`) from the episode keys passed
in, one per env: a scene is a function of its episode key alone, whatever the batch around it, and the
keys give the same scenes on CPU and CUDA. Rejection sampling is vectorised over the batch: for each
agent (a bounded loop over agents, at reset time only), each round r draws ``CANDIDATES_PER_ROUND``
candidates (counters: agent, phase, r) for every env still unplaced and keeps the first valid one.
See ``docs/simulator.md`` ("Scenes") for the decisions taken here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

from navidiff.sim.config import EnvConfig
from navidiff.sim.rng import TAG, uniform

__all__ = ["CANDIDATES_PER_ROUND", "PlacementError", "Scene", "sample_scene", "redraw_goals", "sample_attributes"]

CANDIDATES_PER_ROUND = 8  # candidates per env and round; attempts per agent = 8 * max_placement_rounds


@dataclass
class Scene:
    """A batch of initial scenes; agents are humans first, then static obstacles.

    Attributes:
        robot_pos: (B, 2) robot start on the circle of radius ``circle_radius``.
        robot_goal: (B, 2) robot goal, the antipode of the start.
        robot_theta: (B,) heading from start towards goal, rad.
        pos: (B, N, 2) agent start positions, N = num_humans + num_static.
        goal: (B, N, 2) agent goals (a static obstacle's goal is its position).
        radius: (B, N) agent radii.
        v_pref: (B, N) preferred speeds (0 for static obstacles).
        is_static: (B, N) bool, True for static obstacles.
        mask: (B, N) bool, True for real agents (all True here; padding is the env's business).
    """

    robot_pos: Tensor
    robot_goal: Tensor
    robot_theta: Tensor
    pos: Tensor
    goal: Tensor
    radius: Tensor
    v_pref: Tensor
    is_static: Tensor
    mask: Tensor


def _circle_points(u: Tensor, cfg: EnvConfig) -> Tensor:
    """R (cos a, sin a) + U(-noise, noise)^2 with a = 2 pi u0, noise from (u1, u2); u (..., 3) -> (..., 2)."""
    angle = 2.0 * math.pi * u[..., 0]
    noise = cfg.start_noise * (2.0 * u[..., 1:3] - 1.0)
    return cfg.circle_radius * torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1) + noise


def _square_points(u: Tensor, side: Tensor, cfg: EnvConfig) -> Tensor:
    """CrowdNav square crossing: x = side * u0 * w/2, y = (u1 - 1/2) * w; u (P, C, 2), side (P,) -> (P, C, 2)."""
    x = u[..., 0] * (0.5 * cfg.square_width) * side[:, None]
    y = (u[..., 1] - 0.5) * cfg.square_width
    return torch.stack((x, y), dim=-1)


def _clear_of(cand: Tensor, cand_r: Tensor, pts: Tensor, pts_r: Tensor, pts_ok: Tensor, clearance: float) -> Tensor:
    """(P, C) True where candidate c is >= r + r_k + clearance away from every valid point k.

    cand (P, C, 2), cand_r (P,), pts (P, K, 2), pts_r (P, K), pts_ok (P, K) bool.
    """
    dist = torch.linalg.vector_norm(cand[:, :, None, :] - pts[:, None, :, :], dim=-1)
    need = cand_r[:, None, None] + pts_r[:, None, :] + clearance
    return ((dist >= need) | ~pts_ok[:, None, :]).all(dim=-1)


def _pick_first(cand: Tensor, ok: Tensor) -> tuple[Tensor, Tensor]:
    """First valid candidate per row: (found (P,), choice (P, 2))."""
    first = ok.to(torch.int32).argmax(dim=-1)  # argmax returns the first maximal index
    return ok.any(dim=-1), cand[torch.arange(cand.shape[0], device=cand.device), first]


class PlacementError(ValueError):
    """A scene the rejection sampler could not place (too many or too large agents for the arena)."""


def _placement_error(cfg: EnvConfig, what: str, failed: int, batch: int) -> PlacementError:
    return PlacementError(
        f"env: the scene cannot be placed: {what} found no free spot in {failed} of {batch} envs after "
        f"env.max_placement_rounds={cfg.max_placement_rounds} rounds of {CANDIDATES_PER_ROUND} candidates "
        f"(env.scenario={cfg.scenario!r}, env.num_humans={cfg.num_humans}, env.num_static={cfg.num_static}, "
        f"env.circle_radius={cfg.circle_radius}, env.square_width={cfg.square_width}, "
        f"env.human_radius={cfg.human_radius}, env.randomize_attributes={cfg.randomize_attributes}, "
        f"env.radius_range={cfg.radius_range}, env.placement_clearance={cfg.placement_clearance}, "
        f"env.robot.radius={cfg.robot.radius}); use fewer agents, smaller radii or clearance, "
        f"or a larger circle_radius / square_width"
    )


def _place(
    draw: Callable[[Tensor, int], Tensor],
    cand_r: Tensor,
    pts: Tensor,
    pts_r: Tensor,
    pts_ok: Tensor,
    cfg: EnvConfig,
    what: str,
) -> Tensor:
    """Rejection-sample one point per env clear of the valid ``pts``; (B, 2). Raises if impossible.

    ``draw(rows, r)`` returns round r's (P, C, 2) candidates for the envs ``rows`` (P,) still unplaced.
    """
    batch = cand_r.shape[0]
    out = pts.new_zeros(batch, 2)
    pending = torch.ones(batch, dtype=torch.bool, device=pts.device)
    for r in range(cfg.max_placement_rounds):
        rows = pending.nonzero().squeeze(1)
        if rows.numel() == 0:
            break
        cand = draw(rows, r)
        ok = _clear_of(cand, cand_r[rows], pts[rows], pts_r[rows], pts_ok[rows], cfg.placement_clearance)
        found, choice = _pick_first(cand, ok)
        done = rows[found]
        out[done] = choice[found]
        pending[done] = False
    failed = int(pending.sum())
    if failed:
        raise _placement_error(cfg, what, failed, batch)
    return out


def sample_attributes(key: Tensor, cfg: EnvConfig, dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor]:
    """Per-agent ``radius``, ``v_pref`` and ``is_static``, each (B, N), for the episode keys ``key`` (B,).

    Humans: ``human_radius`` / ``human_v_pref``, or U(radius_range) / U(v_pref_range) when
    ``randomize_attributes``. Static obstacles: the same radius rule, v_pref 0.
    """
    batch, device = key.shape[0], key.device
    n = cfg.num_agents
    is_static = _static_mask(cfg, batch, device)
    if cfg.randomize_attributes:
        (r_lo, r_hi), (v_lo, v_hi) = cfg.radius_range, cfg.v_pref_range
        u = uniform(key, (2, n), dtype, TAG["attributes"])
        radius = r_lo + (r_hi - r_lo) * u[:, 0]
        v_pref = v_lo + (v_hi - v_lo) * u[:, 1]
    else:
        radius = torch.full((batch, n), cfg.human_radius, dtype=dtype, device=device)
        v_pref = torch.full((batch, n), cfg.human_v_pref, dtype=dtype, device=device)
    return radius, torch.where(is_static, 0.0, v_pref), is_static


def _static_mask(cfg: EnvConfig, batch: int, device: torch.device) -> Tensor:
    """(B, N) bool: True for the static obstacles (after the humans)."""
    is_static = torch.zeros(batch, cfg.num_agents, dtype=torch.bool, device=device)
    is_static[:, cfg.num_humans:] = True
    return is_static


def _robot_pose(robot_pos: Tensor) -> tuple[Tensor, Tensor]:
    """The robot's goal (the antipode of its start, (B, 2)) and heading towards it (B,)."""
    robot_goal = -robot_pos
    heading = robot_goal - robot_pos
    return robot_goal, torch.atan2(heading[:, 1], heading[:, 0])


def _agent_name(cfg: EnvConfig, i: int, phase: int) -> str:
    """Agent i as a placement error names it (phase 0 start, 1 goal: square crossing places both)."""
    if i >= cfg.num_humans:
        return f"static obstacle {i - cfg.num_humans}"
    if cfg.scenario == "square_crossing":
        return f"human {i} ({'goal' if phase else 'start'})"
    return f"human {i}"


def sample_scene(key: Tensor, cfg: EnvConfig, dtype: torch.dtype = torch.float32, fused: bool | None = None) -> Scene:
    """Sample one initial scene (robot, humans, static obstacles) per episode key of ``key`` (B,) int64.

    Robot: start R (cos a, sin a) at a uniform angle, goal at the antipode, for both scenarios.
    Circle crossing: start on the circle with per-axis noise, goal = -start, start rejected if
    closer than r_i + r_j + placement_clearance to any placed start or goal (robot's included).
    Square crossing: start on a random side, goal on the opposite side; starts are rejected
    against starts and goals against goals (as CrowdNav). Static obstacles: uniform in
    [-(R-1), R-1]^2, goal = position, rejected against every placed start and goal. The scene of
    row b depends on ``key[b]`` alone (`navidiff.sim.rng`); tensors live on ``key``'s device.
    ``fused`` (None: on CPU when numba is installed) runs `navidiff.sim.scenarios_numba`'s kernel: the
    same draws and rules in float64 arithmetic, the same scenes to rounding.

    Raises:
        PlacementError (a ValueError): an agent cannot be placed within ``max_placement_rounds`` in some env; the
            message names the fields and values involved.
    """
    device, batch = key.device, key.shape[0]
    if cfg.scenario not in ("circle_crossing", "square_crossing"):
        raise ValueError(f"env.scenario={cfg.scenario!r}: allowed 'circle_crossing', 'square_crossing'")
    n_h, n = cfg.num_humans, cfg.num_agents
    if _use_fused(fused, key):
        return _sample_scene_fused(key, cfg, dtype)
    radius, v_pref, is_static = sample_attributes(key, cfg, dtype)

    angle = 2.0 * math.pi * uniform(key, (1,), dtype, TAG["robot"])[:, 0]
    robot_pos = cfg.circle_radius * torch.stack((torch.cos(angle), torch.sin(angle)), dim=-1)
    robot_goal, robot_theta = _robot_pose(robot_pos)

    # slot 0 is the robot, slot k = i + 1 agent i; unplaced slots are masked out of the checks
    starts = torch.zeros(batch, n + 1, 2, dtype=dtype, device=device)
    goals = torch.zeros_like(starts)
    starts[:, 0], goals[:, 0] = robot_pos, robot_goal
    rad = torch.cat((torch.full((batch, 1), cfg.robot.radius, dtype=dtype, device=device), radius), dim=1)
    placed = torch.zeros(batch, n + 1, dtype=torch.bool, device=device)
    placed[:, 0] = True
    c = CANDIDATES_PER_ROUND
    half = cfg.circle_radius - 1.0

    def both() -> tuple[Tensor, Tensor, Tensor]:
        return torch.cat((starts, goals), 1), torch.cat((rad, rad), 1), torch.cat((placed, placed), 1)

    def draws(rows: Tensor, i: int, phase: int, r: int, width: int) -> Tensor:
        return uniform(key[rows], (c, width), dtype, TAG["place"], i, phase, r)

    for i in range(n):
        r_i = radius[:, i]
        if i >= n_h:
            start = _place(lambda rows, r: half * (2.0 * draws(rows, i, 0, r, 2) - 1.0), r_i, *both(), cfg,
                           _agent_name(cfg, i, 0))
            goal = start
        elif cfg.scenario == "square_crossing":
            u_side = uniform(key, (1,), dtype, TAG["side"], i)[:, 0]
            side = torch.where(u_side > 0.5, -1.0, 1.0).to(dtype)
            start = _place(lambda rows, r: _square_points(draws(rows, i, 0, r, 2), side[rows], cfg),
                           r_i, starts, rad, placed, cfg, _agent_name(cfg, i, 0))
            goal = _place(lambda rows, r: _square_points(draws(rows, i, 1, r, 2), -side[rows], cfg),
                          r_i, goals, rad, placed, cfg, _agent_name(cfg, i, 1))
        else:
            # the placed set is symmetric under p -> -p (every start has goal -start), so a start
            # clear of it has a goal clear of it too
            start = _place(lambda rows, r: _circle_points(draws(rows, i, 0, r, 3), cfg), r_i, *both(), cfg,
                           _agent_name(cfg, i, 0))
            goal = -start
        starts[:, i + 1], goals[:, i + 1] = start, goal
        placed[:, i + 1] = True

    return Scene(
        robot_pos=robot_pos,
        robot_goal=robot_goal,
        robot_theta=robot_theta,
        pos=starts[:, 1:].clone(),
        goal=goals[:, 1:].clone(),
        radius=radius,
        v_pref=v_pref,
        is_static=is_static,
        mask=torch.ones(batch, n, dtype=torch.bool, device=device),
    )


def _use_fused(fused: bool | None, key: Tensor) -> bool:
    from navidiff.sim.scenarios_numba import use_fused

    return use_fused(fused, key.device, "scene")


def _sample_scene_fused(key: Tensor, cfg: EnvConfig, dtype: torch.dtype) -> Scene:
    from navidiff.sim.scenarios_numba import sample_scene_fused

    robot_pos, pos, goal, radius, v_pref, failed, phase = sample_scene_fused(key, cfg, dtype, CANDIDATES_PER_ROUND)
    bad = failed > 0
    if bool(bad.any()):  # name the agent the batched sampler stops at: the first one that fails anywhere
        order = torch.where(bad, 2 * failed + phase, torch.iinfo(torch.int64).max)
        first = int(order.min())
        raise _placement_error(cfg, _agent_name(cfg, first // 2 - 1, first % 2), int((order == first).sum()),
                               key.shape[0])
    robot_goal, robot_theta = _robot_pose(robot_pos)
    return Scene(robot_pos=robot_pos, robot_goal=robot_goal, robot_theta=robot_theta, pos=pos, goal=goal,
                 radius=radius, v_pref=v_pref, is_static=_static_mask(cfg, key.shape[0], key.device),
                 mask=torch.ones(key.shape[0], cfg.num_agents, dtype=torch.bool))


def redraw_goals(
    key: Tensor,
    step: Tensor,
    cfg: EnvConfig,
    pos: Tensor,
    goal: Tensor,
    radius: Tensor,
    mask: Tensor,
    is_static: Tensor,
    which: Tensor,
    *,
    robot_pos: Tensor | None = None,
    robot_goal: Tensor | None = None,
    fused: bool | None = None,
) -> Tensor:
    """New goals for the humans flagged in ``which``; returns (B, N, 2) in ``goal``'s dtype, a copy of ``goal`` in
    which only those rows may differ (the input is not modified).

    A new goal is a fresh circle-crossing point R (cos a, sin a) + U(-noise, noise)^2 at a new
    uniform angle (CrowdNav_DSRNN's ``update_human_goal``); for ``square_crossing`` it is a fresh
    square-crossing point on the side opposite the human's current x. It is rejected if closer
    than r_i + r_j + placement_clearance to another real agent's current position or goal (the
    robot's too when ``robot_pos`` / ``robot_goal`` are given), or to a new goal accepted in the
    same round by a lower-index human of the same env. A human without a valid goal after
    ``max_placement_rounds`` rounds keeps its goal. Padded agents and static obstacles never change.

    Round r's candidates of human h in env b are drawn from (``key[b]``, ``step[b]``, h, r) alone.

    Args:
        key: (B,) int64 episode keys; step: (B,) int64 the step whose end the new goals belong to.
        pos, goal: (B, N, 2) current positions and goals.
        radius: (B, N); mask, is_static, which: (B, N) bool.
        robot_pos, robot_goal: optional (B, 2), the robot's radius is ``cfg.robot.radius``.
        fused: None (on CPU with numba) / True: `navidiff.sim.scenarios_numba.redraw_goals_fused`, the same
            draws and rules in float64 arithmetic; False: this torch implementation (the reference).
    """
    if _use_fused(fused, key):
        from navidiff.sim.scenarios_numba import redraw_goals_fused

        return redraw_goals_fused(key, step, cfg, pos, goal, radius, mask, is_static, which, robot_pos, robot_goal,
                                  CANDIDATES_PER_ROUND)
    batch, n = mask.shape
    dtype, device = pos.dtype, pos.device
    clearance, c = cfg.placement_clearance, CANDIDATES_PER_ROUND
    pending = which & mask & ~is_static
    new_goal = goal.clone()
    agent = torch.arange(n, device=device)
    lower = agent[None, :] < agent[:, None]  # [i, j]: j has priority over i
    pair_need = radius[:, :, None] + radius[:, None, :] + clearance
    robot = [p for p in (robot_pos, robot_goal) if p is not None]
    for r in range(cfg.max_placement_rounds):
        env, hum = pending.nonzero(as_tuple=True)
        if env.numel() == 0:
            break
        if cfg.scenario == "square_crossing":
            side = torch.where(pos[env, hum, 0] < 0, 1.0, -1.0).to(dtype)
            cand = _square_points(uniform(key[env], (c, 2), dtype, TAG["goal"], step[env], hum, r), side, cfg)
        else:
            cand = _circle_points(uniform(key[env], (c, 3), dtype, TAG["goal"], step[env], hum, r), cfg)
        others = mask[env] & (agent[None, :] != hum[:, None])
        pts = [pos[env], new_goal[env]] + [p[env, None] for p in robot]
        pts_r = [radius[env]] * 2 + [radius.new_full((env.shape[0], 1), cfg.robot.radius)] * len(robot)
        pts_ok = [others] * 2 + [others.new_ones(env.shape[0], 1)] * len(robot)
        ok = _clear_of(cand, radius[env, hum], torch.cat(pts, 1), torch.cat(pts_r, 1), torch.cat(pts_ok, 1),
                       clearance)
        found, choice = _pick_first(cand, ok)
        # only the envs with a candidate this round (a few at a time while the crowd walks) take part
        envs, local = torch.unique(env, return_inverse=True)
        proposal = new_goal.new_zeros(envs.shape[0], n, 2)
        proposal[local, hum] = choice
        proposed = pending.new_zeros(envs.shape[0], n)
        proposed[local, hum] = found
        # two humans of one env redrawing in the same round: the lower index wins, the other retries
        gap = torch.linalg.vector_norm(proposal[:, :, None] - proposal[:, None], dim=-1)
        clash = (proposed[:, :, None] & proposed[:, None, :] & lower & (gap < pair_need[envs])).any(dim=-1)
        accept = proposed & ~clash
        new_goal[envs] = torch.where(accept[..., None], proposal, new_goal[envs])
        pending[envs] = pending[envs] & ~accept
    return new_goal
