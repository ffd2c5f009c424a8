"""Evaluation metrics of design.md §5, each defined once, vectorised over a batch of episodes.

Input is a rollout record (:func:`navidiff.eval.rollout.rollout_events`, or a dict built by hand
with the same keys): ``robot`` (B, T+1, 2), ``robot_vel`` (B, T, 2), ``d_min_t`` (B, T),
``reward`` (B, T), ``alive`` (B, T) bool, ``start`` / ``goal`` (B, 2), ``robot_radius`` /
``v_pref`` (B,), ``event`` (B,) and ``dt`` (float). Only steps with ``alive`` count; whatever a
record holds after an episode's event is ignored. The formulas are written out in docs/metrics.md.

:func:`per_episode` gives one value per episode, :func:`summarize` the rates with Wilson intervals
and the means with bootstrap intervals, as plain Python numbers (JSON-ready, NaN written as None).
"""
from __future__ import annotations

import math
from typing import Mapping

import torch
from torch import Tensor

from navidiff import keys

SOCIAL_SCORE_VERSION = "navidiff-ss-v1"
Z_95 = 1.959964  # standard-normal quantile of 0.975
DISCOMFORT_DIST = 0.25  # m, design.md §5
GAMMA = 0.99  # design.md §5

Record = Mapping[str, "Tensor | float"]


def masked_mean(values: Tensor, mask: Tensor, dim: int = -1) -> Tensor:
    """Mean of ``values`` where ``mask`` along ``dim``; NaN where the mask is empty."""
    count = mask.sum(dim)
    total = torch.where(mask, values, torch.zeros_like(values)).sum(dim)
    return torch.where(count > 0, total / count.clamp_min(1), torch.full_like(total, float("nan")))


def path_length(robot: Tensor, alive: Tensor) -> Tensor:
    """Length ``L = sum_t alive_t |p_{t+1} - p_t|`` (m) of the robot's polyline.

    Args:
        robot: (B, T+1, 2) positions.
        alive: (B, T) bool, steps of the episode.

    Returns:
        (B,) path length.
    """
    seg = torch.linalg.vector_norm(robot[:, 1:] - robot[:, :-1], dim=-1)
    return torch.where(alive, seg, torch.zeros_like(seg)).sum(-1)


def optimal_length(start: Tensor, goal: Tensor, robot_radius: Tensor) -> Tensor:
    """Straight-line optimum ``L* = max(0, |g - s| - rho)`` (m); the goal radius is the robot's.

    Success is ``|p - g| < rho``, so the shortest successful path enters the goal disc after
    ``|g - s| - rho`` metres.
    """
    return (torch.linalg.vector_norm(goal - start, dim=-1) - robot_radius).clamp_min(0.0)


def discounted_return(reward: Tensor, alive: Tensor, v_pref: Tensor, dt: float, gamma: float = GAMMA) -> Tensor:
    """CrowdNav's return ``sum_t alive_t gamma^(t dt v_pref) r_t``, step index ``t`` from 0.

    As CrowdNav's ``explorer.py`` (``pow(gamma, t * time_step * v_pref)`` over
    ``enumerate(rewards)``): the first reward is undiscounted, the terminal one is included.

    Args:
        reward: (B, T) reward of each step.
        alive: (B, T) bool.
        v_pref: (B,) robot preferred speed (m/s).
        dt: control period (s).
        gamma: discount per unit of ``t dt v_pref``.

    Returns:
        (B,) discounted return.
    """
    t = torch.arange(reward.shape[-1], device=reward.device, dtype=reward.dtype)
    disc = torch.pow(torch.as_tensor(gamma, dtype=reward.dtype), t * dt * v_pref.to(reward.dtype).unsqueeze(-1))
    return torch.where(alive, disc * reward, torch.zeros_like(reward)).sum(-1)


def mean_jerk(robot_vel: Tensor, alive: Tensor, dt: float) -> Tensor:
    """Mean jerk magnitude ``mean_t |v_{t+1} - 2 v_t + v_{t-1}| / dt^2`` (m/s^3) over the episode.

    ``v_t`` is the velocity applied at step ``t``; the sum runs over ``t = 1 .. S-2`` for an
    episode of ``S`` alive steps (the zero velocity before the first step is not used), so the
    value is NaN for episodes shorter than 3 steps.

    Args:
        robot_vel: (B, T, 2) applied velocities.
        alive: (B, T) bool.
        dt: control period (s).

    Returns:
        (B,) mean jerk.
    """
    if robot_vel.shape[1] < 3:
        return torch.full(robot_vel.shape[:1], float("nan"), dtype=robot_vel.dtype, device=robot_vel.device)
    d2 = robot_vel[:, 2:] - 2.0 * robot_vel[:, 1:-1] + robot_vel[:, :-2]
    ok = alive[:, 2:] & alive[:, 1:-1] & alive[:, :-2]
    return masked_mean(torch.linalg.vector_norm(d2, dim=-1) / dt**2, ok)


def social_score(success: Tensor, discomfort_frequency: Tensor, length: Tensor, optimal: Tensor) -> Tensor:
    """Social score v1 ``SS_e = 100 1[success] (1 - df_e) min(1, L*_e / L_e)`` (design.md §5).

    ``min(1, L*/L)`` is taken as 1 when ``L = 0``. A failure scores 0 whatever its other values.
    """
    ratio = torch.where(length > 0, optimal / length.clamp_min(1e-12), torch.ones_like(length)).clamp_max(1.0)
    score = 100.0 * (1.0 - discomfort_frequency) * ratio
    return torch.where(success, score, torch.zeros_like(score))


def per_episode(record: Record, *, discomfort_dist: float = DISCOMFORT_DIST, gamma: float = GAMMA) -> dict[str, Tensor]:
    """Every per-episode metric of a rollout record.

    Args:
        record: rollout record (see the module docstring for its keys).
        discomfort_dist: a step is a discomfort step when ``d_min_t < discomfort_dist`` (m).
        gamma: discount of :func:`discounted_return`.

    Returns:
        (B,) tensors: ``success`` / ``collision`` / ``timeout`` (bool, ``event`` 1 / 2 / 3; an
        episode cut by ``max_steps`` while still running is none of them), ``steps`` (int, alive
        steps ``S``), ``navigation_time`` (``S dt`` s, NaN unless success), ``path_length`` (m),
        ``optimal_length`` (``L*``, m), ``discomfort_steps`` (int), ``discomfort_frequency``
        (discomfort steps / ``S``), ``d_min_discomfort`` (mean ``d_min_t`` over discomfort steps,
        NaN if none), ``min_separation`` (min ``d_min_t`` over alive steps, NaN if no agent was
        ever present), ``discounted_return``, ``jerk`` (m/s^3, NaN if ``S < 3``), ``social_score``; with a
        ``preference`` (B, 3) in the record also the compliance values of `navidiff.eval.compliance.compliance`.
        Discomfort counts every alive step, the terminal one included (a collision step has
        ``d_min_t < 0`` and is a discomfort step).
    """
    alive = record["alive"].bool()
    dt = float(record["dt"])
    event = record["event"]
    d = record["d_min_t"]
    success = event == keys.EVENT_SUCCESS
    steps = alive.sum(-1)
    length = path_length(record["robot"], alive)
    optimal = optimal_length(record["start"], record["goal"], record["robot_radius"]).to(length.dtype)
    disc = alive & (d < discomfort_dist)
    disc_steps = disc.sum(-1)
    # A ratio of counts: float64 whatever the record's dtype, so pooled sums are exact.
    freq = disc_steps.to(torch.float64) / steps.clamp_min(1).to(torch.float64)
    freq = torch.where(steps > 0, freq, torch.full_like(freq, float("nan")))
    # Padding the time axis with one +inf column keeps amin defined for T = 0.
    sep = torch.cat((torch.where(alive, d, torch.full_like(d, math.inf)), d.new_full((d.shape[0], 1), math.inf)), -1)
    sep = sep.amin(-1)
    nav_time = steps.to(length.dtype) * dt
    if "preference" in record:
        from navidiff.eval.compliance import compliance  # built on this module's primitives (masked_mean)

        extra = compliance(record)
    else:
        extra = {}
    return {
        "success": success,
        "collision": event == keys.EVENT_COLLISION,
        "timeout": event == keys.EVENT_TIMEOUT,
        "steps": steps,
        "navigation_time": torch.where(success, nav_time, torch.full_like(nav_time, float("nan"))),
        "path_length": length,
        "optimal_length": optimal,
        "discomfort_steps": disc_steps,
        "discomfort_frequency": freq,
        "d_min_discomfort": masked_mean(d, disc),
        "min_separation": torch.where(torch.isfinite(sep), sep, torch.full_like(sep, float("nan"))),
        "discounted_return": discounted_return(record["reward"], alive, record["v_pref"], dt, gamma),
        "jerk": mean_jerk(record["robot_vel"], alive, dt),
        "social_score": social_score(success, torch.nan_to_num(freq, nan=0.0), length, optimal),
        **extra,
    }


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n``.

    ``(p + z^2/2n ± z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`` with ``p = k/n``; clipped to
    [0, 1] (so 0/n gives lower bound 0 and n/n upper bound 1 exactly). ``n = 0`` gives (NaN, NaN).
    """
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(max(p * (1.0 - p) / n + z * z / (4 * n * n), 0.0)) / denom
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return (lo, hi)


def bootstrap_mean_ci(
    values: Tensor,
    weights: Tensor | None = None,
    *,
    n_resamples: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Mean and percentile-bootstrap interval of ``values``, NaN entries dropped.

    Resamples episodes with replacement ``n_resamples`` times in one ``(R, n)`` index draw from a
    ``torch.Generator`` seeded with ``seed``; the interval is the ``(1 - level)/2`` and
    ``(1 + level)/2`` quantiles (linear interpolation) of the resampled means. With ``weights``
    the statistic is the ratio ``sum w v / sum w`` (e.g. a pooled fraction), resampled by episode.

    Returns:
        ``(mean, lo, hi)``; all NaN when no value is valid, ``(v, v, v)`` for a single one.
    """
    values = values.detach().flatten().to(torch.float64).cpu()
    w = torch.ones_like(values) if weights is None else weights.detach().flatten().to(torch.float64).cpu()
    ok = ~torch.isnan(values) & (w > 0)
    values, w = values[ok], w[ok]
    n = values.numel()
    if n == 0:
        return (math.nan, math.nan, math.nan)
    mean = float((w * values).sum() / w.sum())
    if n == 1 or n_resamples <= 0:
        return (mean, mean, mean) if n == 1 else (mean, math.nan, math.nan)
    gen = torch.Generator().manual_seed(int(seed))
    idx = torch.randint(0, n, (n_resamples, n), generator=gen)
    means = (w[idx] * values[idx]).sum(-1) / w[idx].sum(-1)
    q = torch.tensor([(1.0 - level) / 2.0, (1.0 + level) / 2.0], dtype=torch.float64)
    lo, hi = torch.quantile(means, q).tolist()
    return (mean, lo, hi)


def _num(x: float) -> float | None:
    """A float for JSON: NaN / inf become None."""
    return float(x) if math.isfinite(x) else None


# Means reported by `summarize`: output name -> (per-episode key, subset, weight key).
_MEANS: dict[str, tuple[str, str | None, str | None]] = {
    "navigation_time": ("navigation_time", "success", None),
    "path_length": ("path_length", None, None),
    "path_length_success": ("path_length", "success", None),
    "discomfort_frequency": ("discomfort_frequency", None, None),
    "discomfort_frequency_pooled": ("discomfort_frequency", None, "steps"),
    "d_min_discomfort": ("d_min_discomfort", None, None),
    "d_min_discomfort_pooled": ("d_min_discomfort", None, "discomfort_steps"),
    "min_separation": ("min_separation", None, None),
    "discounted_return": ("discounted_return", None, None),
    "jerk": ("jerk", None, None),
    "social_score": ("social_score", None, None),
    # preference compliance (records with a `preference`; navidiff.eval.compliance)
    "distance_compliance": ("distance_compliance", None, None),
    "distance_shortfall": ("distance_shortfall", None, None),
    "min_human_gap": ("min_human_gap", None, None),
    "speed_ratio": ("speed_ratio", None, None),
    "speed_ratio_success": ("speed_ratio", "success", None),
    "speed_error": ("speed_error", None, None),
    "speed_error_success": ("speed_error", "success", None),
    "side_compliance": ("side_compliance", None, None),
    "side_compliance_pooled": ("side_compliance", None, "passes"),
    "preference_cost": ("preference_cost", None, None),
}


def summarize(data: Record, *, bootstrap: int = 1000, seed: int = 0) -> dict[str, object]:
    """Aggregate metrics of a batch of episodes, JSON-serialisable.

    Args:
        data: a rollout record (summarised with :func:`per_episode`'s defaults) or the dict
            :func:`per_episode` returned.
        bootstrap: number of bootstrap resamples for the mean intervals.
        seed: seed of every bootstrap (each mean draws from its own generator with this seed, so
            a value does not depend on which other metrics are computed).

    Returns:
        ``social_score_version``; counts ``episodes``, ``successes``, ``collisions``,
        ``timeouts``, ``unfinished`` (still running at the record's end), ``steps`` (alive steps,
        all episodes), ``discomfort_steps``; ``success_rate`` / ``collision_rate`` /
        ``timeout_rate`` with ``*_ci`` ``[lo, hi]`` 95 % Wilson intervals; for each mean in
        ``navigation_time`` (successes), ``path_length`` (all), ``path_length_success``,
        ``discomfort_frequency`` (mean of per-episode fractions), ``discomfort_frequency_pooled``
        (all discomfort steps / all alive steps, CrowdNav's), ``d_min_discomfort`` (mean of
        per-episode means), ``d_min_discomfort_pooled`` (mean over all discomfort steps,
        CrowdNav's), ``min_separation``, ``discounted_return``, ``jerk``, ``social_score`` (over
        all episodes, failures at 0), and with a preference ``distance_compliance``, ``distance_shortfall``,
        ``min_human_gap``, ``speed_ratio`` / ``speed_error`` (all, and ``*_success``), ``side_compliance``
        (mean of per-episode shares) and ``side_compliance_pooled`` (passes on side / passes): the value, ``*_ci`` ``[lo, hi]`` 95 % percentile-bootstrap
        interval and ``*_n`` the number of episodes with a valid (non-NaN) value. A mean without
        valid episodes is None (JSON null), its interval ``[None, None]``. Also ``bootstrap`` and
        ``bootstrap_seed``.
    """
    if "alive" in data:
        ep = per_episode(data)
    elif "success" in data:
        ep = data
    else:
        raise ValueError(f"summarize: expected a rollout record (with 'alive') or a per_episode dict "
                         f"(with 'success'), got keys {sorted(data)}")
    n = int(ep["success"].numel())
    counts = {name: int(ep[name].sum()) for name in ("success", "collision", "timeout")}
    out: dict[str, object] = {
        "social_score_version": SOCIAL_SCORE_VERSION,
        "episodes": n,
        "successes": counts["success"],
        "collisions": counts["collision"],
        "timeouts": counts["timeout"],
        "unfinished": n - sum(counts.values()),
        "steps": int(ep["steps"].sum()),
        "discomfort_steps": int(ep["discomfort_steps"].sum()),
        **({"passes": int(ep["passes"].sum())} if "passes" in ep else {}),
    }
    for name, k in counts.items():
        out[f"{name}_rate"] = _num(k / n) if n else None
        out[f"{name}_rate_ci"] = [_num(v) for v in wilson_interval(k, n)]
    for name, (key, subset, weight) in _MEANS.items():
        if key not in ep:  # compliance values need a record with the preference
            continue
        values = ep[key].to(torch.float64)
        if subset is not None:
            values = torch.where(ep[subset], values, torch.full_like(values, math.nan))
        w = None if weight is None else ep[weight]
        mean, lo, hi = bootstrap_mean_ci(values, w, n_resamples=bootstrap, seed=seed)
        valid = ~torch.isnan(values) if w is None else ~torch.isnan(values) & (w > 0)
        out[name] = _num(mean)
        out[f"{name}_ci"] = [_num(lo), _num(hi)]
        out[f"{name}_n"] = int(valid.sum())
    out["bootstrap"] = int(bootstrap)
    out["bootstrap_seed"] = int(seed)
    return out
