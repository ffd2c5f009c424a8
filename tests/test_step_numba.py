"""The fused (Numba) pieces of CrowdSim.step (navidiff.sim.step_numba) against the torch reference.

* the swept distance on random scenes (zero relative velocity, padded agents, an env without agents);
* the goal-change decisions (arrival, periodic tick, the counter-based coins) on a rollout: two simulators,
  fused and torch, stepped with the same actions give the same goals, timers, events and distances;
* a fused simulator refuses to run where it cannot (not CPU).
"""
from __future__ import annotations

import pytest
import torch

from conftest import first_keys
from navidiff.sim import step_numba
from navidiff.sim.collision import swept_distance
from navidiff.sim.config import EnvConfig
from navidiff.sim.core import CrowdSim


def test_the_fused_step_kernels_are_available() -> None:
    assert step_numba.available()  # numba is pinned: without it the comparisons below would compare torch with torch


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_swept_distance_matches_the_torch_path(dtype) -> None:
    g = torch.Generator().manual_seed(0)
    b, n = 4000, 12
    rp, rv = 3 * torch.randn(b, 2, generator=g, dtype=dtype), torch.randn(b, 2, generator=g, dtype=dtype)
    rr = 0.1 + 0.3 * torch.rand(b, generator=g, dtype=dtype)
    pos, vel = 3 * torch.randn(b, n, 2, generator=g, dtype=dtype), torch.randn(b, n, 2, generator=g, dtype=dtype)
    vel[:200] = rv[:200, None]  # no relative motion: t* = 0
    radius = 0.1 + 0.3 * torch.rand(b, n, generator=g, dtype=dtype)
    mask = torch.rand(b, n, generator=g) < 0.8
    mask[7] = False  # no real agent: +inf
    ref = swept_distance(rp, rv, rr, pos, vel, radius, mask, 0.25)
    got = step_numba.swept_distance_fused(rp, rv, rr, pos, vel, radius, mask, 0.25)
    assert got.dtype == dtype and got.shape == (b,)
    assert torch.isinf(got[7]) and torch.isinf(ref[7])
    fin = torch.isfinite(ref)
    # the same expressions in the same dtype; torch's CPU norm is not always correctly rounded: an ulp of the
    # centre distance (~|d| <= 16 m here) before the radii are subtracted (measured: 9.5e-7 / 1.8e-15)
    assert (got[fin] - ref[fin]).abs().max() <= 16 * torch.finfo(dtype).eps
    assert (got == ref).double().mean() > 0.9  # measured: 0.93 in both dtypes


def _pair(dtype: torch.dtype, b: int = 256):
    cfg = EnvConfig(num_humans=10, num_static=1, randomize_attributes=True, goal_change_interval=2.0,
                    goal_change_prob=0.5, end_goal_change_prob=1.0)
    sims = [CrowdSim(cfg, b, dtype=dtype, fused=f) for f in (True, False)]
    key = first_keys(3, b)
    for sim in sims:
        sim.reset(key)
    return cfg, sims, key


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_step_gives_the_torch_rollout(dtype) -> None:
    """60 steps (goal re-draws on arrival and at every 2 s tick) of both simulators from the same scenes."""
    cfg, (fused, ref), key = _pair(dtype)
    assert fused.fused and not ref.fused
    g = torch.Generator().manual_seed(5)
    redrawn = 0
    for _ in range(60):
        action = torch.rand(key.shape[0], 2, generator=g, dtype=dtype) * 2 - 1
        goals_before = ref.state.goal.clone()
        a, b = fused.step(action, key), ref.step(action, key)
        redrawn += int(((ref.state.goal != goals_before).any(-1)).sum())
        if dtype == torch.float64:  # the rollouts stay together to rounding
            torch.testing.assert_close(fused.state.pos, ref.state.pos, rtol=0, atol=1e-9)
            torch.testing.assert_close(fused.state.goal, ref.state.goal, rtol=0, atol=1e-9)
            assert torch.equal(a.event, b.event) and torch.equal(a.terminated, b.terminated)
            torch.testing.assert_close(a.d_min, b.d_min, rtol=0, atol=1e-9)
        assert torch.equal(fused.state.goal_timer, ref.state.goal_timer)  # the same ticks
        done = a.terminated | a.truncated
        if dtype == torch.float32:  # the crowds may drift apart by an ulp; compare the step, then re-align
            torch.testing.assert_close(a.d_min, b.d_min, rtol=0, atol=1e-4)
            fused.state = ref.state
        if bool(done.any()):  # stop finished envs moving apart: both keep the reference state
            fused.state = ref.state
    assert redrawn > 100  # the decisions were exercised (arrivals and ticks)


def test_fused_goal_flags_match_the_torch_decisions() -> None:
    """One step's decisions from a state where many humans sit on their goals and the tick is due."""
    cfg, (fused, ref), key = _pair(torch.float32, b=512)
    s = ref.state
    s.pos[:, :5] = s.goal[:, :5]  # arrived
    s.goal_timer[:] = cfg.goal_change_interval - 0.5 * cfg.time_step  # the tick threshold itself
    step = torch.full((key.shape[0],), 7)
    got = fused._update_goals(key, step, s, s.pos, s.robot_pos, s.goal_timer.clone())
    exp = ref._update_goals(key, step, s, s.pos, s.robot_pos, s.goal_timer.clone())
    assert torch.equal(got[1], exp[1]) and bool((exp[1] == 0).all())  # every timer reset at the threshold
    assert torch.equal(got[0] != s.goal, exp[0] != s.goal)  # the same humans re-drawn
    assert (exp[0] != s.goal).any(-1).double().mean() > 0.5
    torch.testing.assert_close(got[0], exp[0], rtol=0, atol=1e-4)


def test_fused_step_refuses_a_device_it_cannot_run_on() -> None:
    with pytest.raises(ValueError, match="fused step kernels run on CPU"):
        CrowdSim(EnvConfig(num_humans=2), 2, device="meta", fused=True)
