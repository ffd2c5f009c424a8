"""Social force: exact match of CrowdNav_DSRNN's human policy, hand-computed cases, dtypes."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from navidiff.sim.social_force import sf_step

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def test_matches_dsrnn_rollouts(shared_data) -> None:
    """40-step rollouts of all 100 recorded scenarios at once, from the recorded initial state."""
    meta = json.loads(shared_data("social_force", "dsrnn_sf_vectors.json").read_text())
    data = np.load(shared_data("social_force", "dsrnn_sf_vectors.npz"))
    prm, dt = meta["sf_params"], float(meta["time_step"])
    mask = torch.from_numpy(data["mask"])
    ref_p = torch.from_numpy(data["positions"])  # (S, T+1, N, 2), NaN pad
    ref_v = torch.from_numpy(data["velocities"])
    pad = ~mask[:, None, :, None]
    # the simulator contract: padded agents hold zeros, not NaN
    p = torch.where(pad[:, 0], 0.0, ref_p[:, 0])
    v = torch.where(pad[:, 0], 0.0, ref_v[:, 0])
    goals = torch.nan_to_num(torch.from_numpy(data["goals"]))
    radius = torch.nan_to_num(torch.from_numpy(data["radius"]))
    v_pref = torch.nan_to_num(torch.from_numpy(data["v_pref"]))
    assert p.dtype == torch.float64
    err_p = err_v = 0.0
    steps = ref_p.shape[1] - 1
    for t in range(steps):
        v = sf_step(p, v, goals, radius, v_pref, mask, A=prm["A"], B=prm["B"], KI=prm["KI"], dt=dt)
        p = p + v * dt
        m = mask[..., None].expand_as(p)
        err_p = max(err_p, (p - ref_p[:, t + 1])[m].abs().max().item())
        err_v = max(err_v, (v - ref_v[:, t + 1])[m].abs().max().item())
        assert torch.all(v[~mask] == 0)
    print(f"DSRNN social force, {steps} steps x {mask.shape[0]} scenarios: "
          f"max |dp| = {err_p:.3e}, max |dv| = {err_v:.3e}")
    # DSRNN computes in float64 numpy; only summation order differs: measured max 4e-14
    assert err_p < 1e-12 and err_v < 1e-12


def test_two_agents_by_hand() -> None:
    """Two agents 1 m apart plus a padded (NaN) slot; values worked out on paper."""
    nan = float("nan")
    p = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [nan, nan]]], dtype=torch.float64)
    v = torch.tensor([[[0.0, 0.0], [0.0, 0.0], [nan, nan]]], dtype=torch.float64)
    g = torch.tensor([[[5.0, 0.0], [1.0, 5.0], [nan, nan]]], dtype=torch.float64)
    r = torch.tensor([[0.3, 0.3, nan]], dtype=torch.float64)
    vp = torch.tensor([[1.0, 1.0, nan]], dtype=torch.float64)
    mask = torch.tensor([[True, True, False]])
    out = sf_step(p, v, g, r, vp, mask, A=2.0, B=1.0, KI=1.0, dt=0.25)
    push = 2.0 * math.exp((0.6 - 1.0) / 1.0)  # repulsion magnitude, along the x axis
    expected = torch.tensor([[[0.25 * (1.0 - push), 0.0], [0.25 * push, 0.25], [0.0, 0.0]]],
                            dtype=torch.float64)
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-15)

    # a large dt makes agent 1's speed exceed v_pref: the result is clipped onto |v| = v_pref
    out = sf_step(p, v, g, r, vp * 0.5, mask, A=2.0, B=1.0, KI=1.0, dt=10.0)
    raw = 10.0 * torch.tensor([push, 0.5], dtype=torch.float64)  # v_pref 0.5 scales the goal term
    torch.testing.assert_close(out[0, 1], raw / raw.norm() * 0.5, rtol=0, atol=1e-15)


def test_degenerate_inputs_are_finite() -> None:
    """An agent on its goal and two coincident agents give finite, documented results."""
    p = torch.tensor([[[0.0, 0.0], [2.0, 2.0], [2.0, 2.0]]])
    v = torch.zeros(1, 3, 2)
    g = torch.tensor([[[0.0, 0.0], [3.0, 2.0], [2.0, 3.0]]])
    r = torch.full((1, 3), 0.3)
    vp = torch.ones(1, 3)
    mask = torch.ones(1, 3, dtype=torch.bool)
    out = sf_step(p, v, g, r, vp, mask, A=2.0, B=1.0, KI=1.0, dt=0.25)
    assert torch.isfinite(out).all()
    # agent 0 sits on its goal: only the (tiny, far) repulsion of agents 1 and 2 acts on it
    d = math.sqrt(8.0)
    per_axis = 0.25 * 2 * (2.0 * math.exp(0.6 - d) * -2.0 / d)  # dt * two agents * A e^.. (p0-pj)/d
    torch.testing.assert_close(out[0, 0], torch.tensor([per_axis, per_axis]), atol=1e-7, rtol=0)
    # coincident agents 1 and 2 feel only their goal term and agent 0's push
    assert out[0, 1, 0] > 0.2 and out[0, 2, 1] > 0.2
    # static obstacles (v_pref 0, goal = position) never move
    out = sf_step(p, v, p, r, torch.zeros(1, 3), mask, A=2.0, B=1.0, KI=1.0, dt=0.25)
    assert torch.all(out == 0)


@pytest.mark.parametrize("device", DEVICES)
def test_dtype_and_device(device: str) -> None:
    """float32 follows float64 closely; output keeps the inputs' dtype and device."""
    gen = torch.Generator().manual_seed(0)
    b, n = 8, 6
    p = torch.rand(b, n, 2, generator=gen, dtype=torch.float64) * 6 - 3
    v = torch.rand(b, n, 2, generator=gen, dtype=torch.float64) - 0.5
    g = -p
    r = torch.full((b, n), 0.3, dtype=torch.float64)
    vp = torch.ones(b, n, dtype=torch.float64)
    mask = torch.rand(b, n, generator=gen) < 0.8
    kw = dict(A=2.0, B=1.0, KI=1.0, dt=0.25)
    ref = sf_step(p, v, g, r, vp, mask, **kw)
    for dtype in (torch.float32, torch.float64):
        args = [x.to(device=device, dtype=dtype) for x in (p, v, g, r, vp)]
        out = sf_step(*args[:5], mask.to(device), **kw)
        assert out.dtype == dtype and out.device.type == device
        tol = 1e-5 if dtype == torch.float32 else 1e-12
        torch.testing.assert_close(out.cpu().double(), ref, atol=tol, rtol=0)
