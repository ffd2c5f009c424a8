"""Metrics on hand-built rollout records with known answers (no env is run)."""
from __future__ import annotations

import json
import math
from typing import Sequence

import pytest
import torch
from torch import Tensor

from navidiff import keys
from navidiff.eval.metrics import (
    SOCIAL_SCORE_VERSION,
    bootstrap_mean_ci,
    per_episode,
    summarize,
    wilson_interval,
)

DT = 0.25
RHO = 0.3


def make_record(
    episodes: Sequence[dict],
    *,
    dt: float = DT,
    pad: int = 3,
    garbage: float = 7.0,
) -> dict[str, Tensor | float]:
    """Record of episodes given as ``path`` (S+1 points), ``event``, optional ``d`` / ``r`` (S values).

    Every episode is padded to a common ``T`` (its longest plus ``pad``) with ``garbage`` in every
    per-step field after its event, so metrics must use ``alive`` to get the right answer.
    Velocities are the finite differences of the path; the goal is ``goal`` or the last point.
    """
    t_max = max(len(e["path"]) - 1 for e in episodes) + pad
    b = len(episodes)
    robot = torch.full((b, t_max + 1, 2), garbage, dtype=torch.float64)
    vel = torch.full((b, t_max, 2), garbage, dtype=torch.float64)
    d = torch.full((b, t_max), -garbage, dtype=torch.float64)
    r = torch.full((b, t_max), 100 * garbage, dtype=torch.float64)
    alive = torch.zeros(b, t_max, dtype=torch.bool)
    for i, e in enumerate(episodes):
        p = torch.as_tensor(e["path"], dtype=torch.float64)
        s = p.shape[0] - 1
        robot[i, : s + 1] = p
        vel[i, :s] = (p[1:] - p[:-1]) / dt
        d[i, :s] = torch.as_tensor(e.get("d", [1.0] * s), dtype=torch.float64)
        r[i, :s] = torch.as_tensor(e.get("r", [0.0] * s), dtype=torch.float64)
        alive[i, :s] = True
    return {
        "robot": robot,
        "robot_vel": vel,
        "d_min_t": d,
        "reward": r,
        "alive": alive,
        "start": robot[:, 0].clone(),
        "goal": torch.stack([torch.as_tensor(e.get("goal", e["path"][-1]), dtype=torch.float64) for e in episodes]),
        "robot_radius": torch.full((b,), RHO, dtype=torch.float64),
        "v_pref": torch.as_tensor([e.get("v_pref", 1.0) for e in episodes], dtype=torch.float64),
        "event": torch.as_tensor([e["event"] for e in episodes]),
        "steps": alive.sum(-1),
        "dt": dt,
    }


def line(x0: float, x1: float, steps: int) -> list[list[float]]:
    """``steps + 1`` evenly spaced points from ``(x0, 0)`` to ``(x1, 0)``."""
    return [[x0 + (x1 - x0) * k / steps, 0.0] for k in range(steps + 1)]


def test_event_flags_and_rates() -> None:
    rec = make_record(
        [
            {"path": line(0, 1, 4), "event": keys.EVENT_SUCCESS},
            {"path": line(0, 1, 4), "event": keys.EVENT_COLLISION},
            {"path": line(0, 1, 4), "event": keys.EVENT_TIMEOUT},
            {"path": line(0, 1, 4), "event": keys.EVENT_TIMEOUT},
            {"path": line(0, 1, 4), "event": keys.EVENT_RUNNING},
        ]
    )
    ep = per_episode(rec)
    assert ep["success"].tolist() == [True, False, False, False, False]
    assert ep["collision"].tolist() == [False, True, False, False, False]
    assert ep["timeout"].tolist() == [False, False, True, True, False]
    s = summarize(rec, bootstrap=50)
    assert (s["episodes"], s["successes"], s["collisions"], s["timeouts"], s["unfinished"]) == (5, 1, 1, 2, 1)
    assert s["success_rate"] == pytest.approx(0.2)
    assert s["timeout_rate"] == pytest.approx(0.4)
    assert s["success_rate_ci"] == pytest.approx(list(wilson_interval(1, 5)))


def test_path_length_of_polyline() -> None:
    # (0,0) -> (3,0) -> (3,4): 3 + 4 m, with uneven steps.
    path = [[0, 0], [1, 0], [3, 0], [3, 1], [3, 4]]
    ep = per_episode(make_record([{"path": path, "event": keys.EVENT_COLLISION}]))
    assert ep["path_length"].item() == pytest.approx(7.0)
    assert ep["steps"].item() == 4


def test_navigation_time_successes_only() -> None:
    rec = make_record(
        [
            {"path": line(0, 3, 12), "event": keys.EVENT_SUCCESS},
            {"path": line(0, 3, 8), "event": keys.EVENT_SUCCESS},
            {"path": line(0, 1, 5), "event": keys.EVENT_COLLISION},
        ]
    )
    ep = per_episode(rec)
    assert ep["navigation_time"][:2].tolist() == pytest.approx([3.0, 2.0])
    assert math.isnan(ep["navigation_time"][2].item())
    s = summarize(rec, bootstrap=50)
    assert s["navigation_time"] == pytest.approx(2.5)
    assert s["navigation_time_n"] == 2
    assert s["path_length"] == pytest.approx(7.0 / 3.0)
    assert s["path_length_success"] == pytest.approx(3.0)


def test_discomfort_and_min_separation() -> None:
    rec = make_record(
        [
            {"path": line(0, 1, 4), "event": keys.EVENT_TIMEOUT, "d": [1.0, 0.2, 0.1, 0.5]},
            {"path": line(0, 1, 2), "event": keys.EVENT_TIMEOUT, "d": [0.3, 0.05]},
            {"path": line(0, 1, 2), "event": keys.EVENT_TIMEOUT, "d": [0.3, 0.4]},
        ]
    )
    ep = per_episode(rec)
    assert ep["discomfort_steps"].tolist() == [2, 1, 0]
    assert ep["discomfort_frequency"].tolist() == pytest.approx([0.5, 0.5, 0.0])
    assert ep["d_min_discomfort"][:2].tolist() == pytest.approx([0.15, 0.05])
    assert math.isnan(ep["d_min_discomfort"][2].item())
    assert ep["min_separation"].tolist() == pytest.approx([0.1, 0.05, 0.3])
    s = summarize(rec, bootstrap=50)
    assert s["discomfort_frequency"] == pytest.approx(1.0 / 3.0)  # mean of 0.5, 0.5, 0
    assert s["discomfort_frequency_pooled"] == pytest.approx(3.0 / 8.0)  # CrowdNav: 3 of 8 steps
    assert s["d_min_discomfort"] == pytest.approx(0.1)  # mean of 0.15 and 0.05
    assert s["d_min_discomfort_pooled"] == pytest.approx((0.2 + 0.1 + 0.05) / 3)
    assert s["d_min_discomfort_n"] == 2
    # The threshold is a parameter.
    ep2 = per_episode(rec, discomfort_dist=0.15)
    assert ep2["discomfort_steps"].tolist() == [1, 1, 0]


def test_min_separation_nan_without_agents() -> None:
    ep = per_episode(make_record([{"path": line(0, 1, 3), "event": keys.EVENT_TIMEOUT, "d": [math.inf] * 3}]))
    assert math.isnan(ep["min_separation"].item())
    assert ep["discomfort_steps"].item() == 0


def test_discounted_return_hand_computed() -> None:
    rec = make_record(
        [
            {"path": line(0, 1, 3), "event": keys.EVENT_SUCCESS, "r": [1.0, 2.0, 3.0]},
            {"path": line(0, 1, 3), "event": keys.EVENT_SUCCESS, "r": [1.0, 2.0, 3.0], "v_pref": 2.0},
        ]
    )
    ep = per_episode(rec, gamma=0.9)
    # CrowdNav: sum_t gamma^(t dt v_pref) r_t, t = 0, 1, 2.
    want1 = 1.0 + 0.9**0.25 * 2.0 + 0.9**0.5 * 3.0
    want2 = 1.0 + 0.9**0.5 * 2.0 + 0.9**1.0 * 3.0
    assert ep["discounted_return"].tolist() == pytest.approx([want1, want2])


def test_jerk_constant_acceleration_and_cubic() -> None:
    a, c, n = 0.8, 0.5, 10
    ts = [k * DT for k in range(n + 1)]
    quad = [[0.5 * a * t * t, 0.2 * t] for t in ts]  # constant acceleration: zero jerk
    cubic = [[c * t**3, 0.0] for t in ts]  # third derivative 6c, exact under finite differences
    rec = make_record(
        [
            {"path": quad, "event": keys.EVENT_TIMEOUT},
            {"path": cubic, "event": keys.EVENT_TIMEOUT},
            {"path": line(0, 1, 2), "event": keys.EVENT_COLLISION},  # 2 steps: undefined
        ]
    )
    jerk = per_episode(rec)["jerk"]
    assert jerk[0].item() == pytest.approx(0.0, abs=1e-9)
    assert jerk[1].item() == pytest.approx(6.0 * c)
    assert math.isnan(jerk[2].item())


def test_social_score_hand_cases() -> None:
    # Goal at (4, 0), radius 0.3: L* = 3.7. Straight to the disc edge scores 100.
    straight = line(0, 3.7, 10)
    detour = [[0, 0], [1.85, 1.0], [3.7, 0.0]]
    half = math.hypot(1.85, 1.0)
    detour2 = line(0, 3.7, 5) + [[3.7 - 3.7 * k / 5, 0.0] for k in range(1, 6)] + line(0, 3.7, 5)[1:]  # 3 x L*
    rec = make_record(
        [
            {"path": straight, "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0]},
            {"path": detour, "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0]},
            {"path": straight, "event": keys.EVENT_COLLISION, "goal": [4.0, 0.0]},
            {"path": line(0, 3.7, 4), "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0], "d": [1.0, 0.1, 0.2, 1.0]},
            {"path": detour2, "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0]},
        ]
    )
    ep = per_episode(rec)
    assert ep["optimal_length"].tolist() == pytest.approx([3.7] * 5)
    want = [100.0, 100.0 * 3.7 / (2 * half), 0.0, 50.0, 100.0 / 3.0]
    assert ep["social_score"].tolist() == pytest.approx(want)
    s = summarize(rec, bootstrap=50)
    assert s["social_score"] == pytest.approx(sum(want) / 5)  # failures count as 0
    assert s["social_score_n"] == 5


def test_social_score_twice_the_length_is_50() -> None:
    # 0 -> 3.7 -> back to 1.85 -> 3.7 along x: 7.4 m = 2 L*.
    two = line(0, 3.7, 2) + [[1.85, 0.0], [3.7, 0.0]]
    ep = per_episode(make_record([{"path": two, "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0]}]))
    assert ep["path_length"].item() == pytest.approx(7.4)
    assert ep["social_score"].item() == pytest.approx(50.0)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=5e-5)
    z2n = 1.959964**2 / 10
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2n / (1 + z2n)))
    assert wilson_interval(10, 10) == pytest.approx((1.0 - z2n / (1 + z2n), 1.0))
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_bootstrap_mean_ci() -> None:
    gen = torch.Generator().manual_seed(1)
    small = torch.randn(20, generator=gen, dtype=torch.float64) + 3.0
    large = torch.randn(2000, generator=gen, dtype=torch.float64) + 3.0
    m, lo, hi = bootstrap_mean_ci(small, seed=0)
    assert m == pytest.approx(small.mean().item())
    assert lo < m < hi
    _, lo2, hi2 = bootstrap_mean_ci(large, seed=0)
    assert hi2 - lo2 < (hi - lo) / 5  # width ~ 1/sqrt(n): 10x fewer is expected
    assert bootstrap_mean_ci(small, seed=0) == bootstrap_mean_ci(small, seed=0)
    assert bootstrap_mean_ci(small, seed=0) != bootstrap_mean_ci(small, seed=1)
    # NaN dropped; empty and single-value edge cases.
    with_nan = torch.cat((small, torch.tensor([math.nan], dtype=torch.float64)))
    assert bootstrap_mean_ci(with_nan)[0] == pytest.approx(m)
    assert all(math.isnan(v) for v in bootstrap_mean_ci(torch.tensor([math.nan])))
    assert bootstrap_mean_ci(torch.tensor([2.5])) == (2.5, 2.5, 2.5)
    # Weighted: the pooled ratio sum(w v) / sum(w).
    v, w = torch.tensor([0.5, 0.0, 1.0]), torch.tensor([4.0, 2.0, 2.0])
    pm, plo, phi = bootstrap_mean_ci(v, w, n_resamples=200)
    assert pm == pytest.approx(4.0 / 8.0)
    assert 0.0 <= plo <= pm <= phi <= 1.0


def test_steps_after_event_are_ignored() -> None:
    eps = [
        {"path": line(0, 3.7, 6), "event": keys.EVENT_SUCCESS, "goal": [4.0, 0.0], "d": [0.2, 1, 1, 1, 1, 0.1],
         "r": [0.1, 0.2, 0.3, 0.4, 0.5, 10.0]},
        {"path": [[0, 0], [0.5, 0.5], [1, 0], [1.5, 0.5]], "event": keys.EVENT_COLLISION, "d": [1, 0.5, -0.1],
         "r": [0.0, 0.0, -20.0]},
    ]
    a = per_episode(make_record(eps, pad=1, garbage=7.0))
    b = per_episode(make_record(eps, pad=9, garbage=-3.0))
    for name in a:
        torch.testing.assert_close(a[name], b[name], equal_nan=True, msg=name)
    assert a["steps"].tolist() == [6, 3]
    assert a["path_length"][1].item() == pytest.approx(3 * math.sqrt(0.5))
    assert a["min_separation"].tolist() == pytest.approx([0.1, -0.1])


def test_summarize_json_and_nan_safety() -> None:
    rec = make_record([{"path": line(0, 1, 2), "event": keys.EVENT_COLLISION, "d": [0.5, -0.1]}] * 3)
    s = summarize(rec, bootstrap=100, seed=3)
    text = json.dumps(s, allow_nan=False)  # None for NaN, plain floats and lists
    assert json.loads(text) == s
    assert s["social_score_version"] == SOCIAL_SCORE_VERSION == "navidiff-ss-v1"
    assert s["navigation_time"] is None and s["navigation_time_ci"] == [None, None]
    assert s["navigation_time_n"] == 0 and s["path_length_success"] is None
    assert s["jerk"] is None  # episodes of 2 steps
    assert s["social_score"] == 0.0
    assert s["success_rate"] == 0.0 and s["collision_rate_ci"][1] == 1.0
    # A per_episode dict gives the same summary as the record.
    assert summarize(per_episode(rec), bootstrap=100, seed=3) == s
    with pytest.raises(ValueError, match="alive"):
        summarize({"event": rec["event"]})
