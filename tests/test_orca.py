"""Batched ORCA against RVO2's recorded velocities, hand-computed cases and invariants."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from conftest import shared_data_path
from navidiff.sim.orca import _lp2, orca_lines, orca_neighbours, orca_step


def _load(name: str) -> dict:
    """Every recorded step of every scenario as one batch of one-step problems (float64)."""
    data = np.load(shared_data_path("orca", f"{name}.npz"))
    meta = json.loads(shared_data_path("orca", f"{name}.json").read_text())
    s, t1, n, _ = data["positions"].shape
    t = t1 - 1
    flat = lambda a: torch.tensor(np.nan_to_num(a).reshape(s * t, *a.shape[2:]))  # noqa: E731
    per_step = lambda a: flat(np.repeat(a[:, None], t, 1))  # noqa: E731
    params = meta["orca_params"]
    return dict(
        positions=flat(data["positions"][:, :t]),
        velocities=flat(data["velocities"][:, :t]),
        pref_velocities=flat(data["pref_velocities"]),
        radius=per_step(data["sim_radius"]),
        max_speed=per_step(data["max_speed"]),
        mask=per_step(data["mask"]).bool(),
        target=flat(data["velocities"][:, 1:]),
        n_neighbors=flat(data["n_neighbors"][:, :t].astype(np.int64)),
        kw=dict(
            neighbor_dist=params["neighbor_dist"],
            max_neighbors=params["max_neighbors"],
            time_horizon=params["time_horizon"],
            dt=meta["time_step"],
        ),
    )


def _step(case: dict) -> torch.Tensor:
    return orca_step(
        case["positions"], case["velocities"], case["pref_velocities"], case["radius"],
        case["max_speed"], case["mask"], **case["kw"],
    )


@pytest.fixture(scope="module", params=["orca_vectors", "orca_vectors_randattr"])
def recorded(request):
    case = _load(request.param)
    out = _step(case)
    err = (out - case["target"]).abs().amax(-1)[case["mask"]]
    return request.param, case, out, err


def test_one_step_matches_rvo2(recorded):
    name, _, _, err = recorded
    q = torch.quantile(err, torch.tensor([0.5, 0.99, 0.999], dtype=err.dtype)).tolist()
    within_1e4 = (err <= 1e-4).double().mean().item()
    within_1e2 = (err <= 1e-2).double().mean().item()
    print(f"\n{name}: {err.numel()} agent-steps, median {q[0]:.3g}, q99 {q[1]:.3g}, "
          f"q99.9 {q[2]:.3g}, max {err.max():.3g}, within 1e-4 {within_1e4:.5f}, within 1e-2 {within_1e2:.5f}")
    # RVO2 computes in float32: 1e-6 m of input noise alone moves v[t+1] by ~1e-4 at q99.9. Measured
    # (float64, both recordings): median 2.3e-8 / 2.4e-8, within 1e-4 0.99990 / 0.99996, within 1e-2
    # 0.99998 / 1.0 (2 of 88,200 agent-steps above 1e-2, each RVO2's own float32 sensitivity:
    # tests/test_orca_pyrvo.py::test_recorded_cases_above_1e2_are_rvo2_float32_sensitivity).
    assert q[0] < 1e-7
    assert within_1e4 >= 0.9998
    assert within_1e2 >= 0.99995


def test_neighbour_counts_match_rvo2(recorded):
    _, case, _, _ = recorded
    _, valid = orca_neighbours(
        case["positions"], case["mask"],
        neighbor_dist=case["kw"]["neighbor_dist"], max_neighbors=case["kw"]["max_neighbors"],
    )
    counts = valid.sum(-1)
    assert torch.equal(counts[case["mask"]], case["n_neighbors"][case["mask"]])


def test_colliding_branch_and_lp3_are_exercised_and_exact(recorded):
    """The already-colliding half-plane and the LP3 fallback each match RVO2 on their own."""
    _, case, out, _ = recorded
    pos, mask = case["positions"], case["mask"]
    rel = pos.unsqueeze(-3) - pos.unsqueeze(-2)
    dist = rel.norm(dim=-1)
    comb = case["radius"].unsqueeze(-1) + case["radius"].unsqueeze(-2)
    pair = mask.unsqueeze(-1) & mask.unsqueeze(-2) & ~torch.eye(pos.shape[1], dtype=torch.bool)
    overlapping = ((dist <= comb) & pair).any(-1) & mask

    idx, valid = orca_neighbours(pos, mask, neighbor_dist=case["kw"]["neighbor_dist"],
                                 max_neighbors=case["kw"]["max_neighbors"])
    lines = orca_lines(pos, case["velocities"], case["radius"], idx, valid,
                       time_horizon=case["kw"]["time_horizon"], dt=case["kw"]["dt"])
    b, n, k = valid.shape
    pref = case["pref_velocities"].reshape(-1, 2)
    _, _, fail = _lp2(lines, case["max_speed"].reshape(-1), pref[:, 0], pref[:, 1], False, k)
    lp3 = (fail < k).reshape(b, n) & mask

    err = (out - case["target"]).abs().amax(-1)
    for name, sel in (("colliding", overlapping), ("lp3", lp3)):
        assert sel.sum() > 20, f"reference exercises the {name} branch"
        e = err[sel]
        print(f"\n{name}: {int(sel.sum())} agent-steps, median err {e.median():.3g}")
        assert e.median() < 1e-6
        assert (e <= 1e-2).double().mean() >= 0.99


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_overlapping_pair_separates_in_one_step(backend):
    # Hand computation: relPos (0.4, 0), relVel 0, dt 0.25 -> w = (-1.6, 0), u = (0.6*4 - 1.6)(-1, 0),
    # half of it each: the line is vx <= -0.4 for agent 0 and vx >= 0.4 for agent 1.
    pos = torch.tensor([[[0.0, 0.0], [0.4, 0.0]]], dtype=torch.float64)
    zeros = torch.zeros_like(pos)
    out = orca_step(pos, zeros, zeros, torch.full((1, 2), 0.3, dtype=torch.float64),
                    torch.ones(1, 2, dtype=torch.float64), torch.ones(1, 2, dtype=torch.bool),
                    neighbor_dist=10, max_neighbors=10, time_horizon=5, dt=0.25, backend=backend)
    assert torch.allclose(out, torch.tensor([[[-0.4, 0.0], [0.4, 0.0]]], dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_lone_agent_gets_clipped_preferred_velocity(backend):
    pos = torch.tensor([[[0.0, 0.0], [50.0, 0.0]]])
    pref = torch.tensor([[[3.0, 4.0], [0.3, -0.4]]])
    out = orca_step(pos, torch.zeros_like(pos), pref, torch.full((1, 2), 0.3), torch.ones(1, 2),
                    torch.ones(1, 2, dtype=torch.bool), neighbor_dist=10, max_neighbors=-1,
                    time_horizon=5, dt=0.25, backend=backend)
    assert torch.allclose(out, torch.tensor([[[0.6, 0.8], [0.3, -0.4]]]), atol=1e-6)


def _random_scene(b: int, n: int, seed: int, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    pos = (torch.rand(b, n, 2, generator=g, dtype=dtype) - 0.5) * 8
    vel = (torch.rand(b, n, 2, generator=g, dtype=dtype) - 0.5) * 2
    pref = (torch.rand(b, n, 2, generator=g, dtype=dtype) - 0.5) * 3
    radius = 0.2 + 0.2 * torch.rand(b, n, generator=g, dtype=dtype)
    speed = 0.5 + torch.rand(b, n, generator=g, dtype=dtype)
    mask = torch.rand(b, n, generator=g) < 0.85
    return pos, vel, pref, radius, speed, mask


KW = dict(neighbor_dist=10.0, max_neighbors=-1, time_horizon=5.0, dt=0.25)


def test_feasible_solutions_satisfy_every_half_plane_and_speed():
    pos, vel, pref, radius, speed, mask = _random_scene(256, 8, 0)
    out = orca_step(pos, vel, pref, radius, speed, mask, **KW)
    idx, valid = orca_neighbours(pos, mask, neighbor_dist=10.0, max_neighbors=-1)
    ln = orca_lines(pos, vel, radius, idx, valid, time_horizon=5.0, dt=0.25)
    b, n, k = valid.shape
    pr = pref.reshape(-1, 2)
    _, _, fail = _lp2(ln, speed.reshape(-1), pr[:, 0], pr[:, 1], False, k)
    feasible = (fail == k) & mask.reshape(-1)
    ox, oy = out.reshape(-1, 2)[:, 0], out.reshape(-1, 2)[:, 1]
    viol = (ln.dx * (ln.py - oy) - ln.dy * (ln.px - ox)) * ln.act  # (K, M), > 0 means violated
    assert feasible.sum() > 100
    assert viol[:, feasible].max() < 1e-9
    assert (out.norm(dim=-1) <= speed + 1e-9).all()
    assert (out[~mask] == 0).all()


def test_permutation_translation_and_padding_equivariance():
    pos, vel, pref, radius, speed, mask = _random_scene(64, 7, 1)
    out = orca_step(pos, vel, pref, radius, speed, mask, **KW)
    perm = torch.randperm(7, generator=torch.Generator().manual_seed(3))
    out_p = orca_step(pos[:, perm], vel[:, perm], pref[:, perm], radius[:, perm], speed[:, perm],
                      mask[:, perm], **KW)
    assert torch.allclose(out_p, out[:, perm], atol=1e-9)
    out_t = orca_step(pos + torch.tensor([3.0, -7.0], dtype=pos.dtype), vel, pref, radius, speed, mask, **KW)
    assert torch.allclose(out_t, out, atol=1e-9)
    # Padded slots with garbage state change nothing.
    junk = torch.where(mask.unsqueeze(-1), pos, torch.zeros_like(pos))
    out_j = orca_step(junk, vel, pref, radius, speed, mask, **KW)
    assert torch.allclose(out_j, out, atol=1e-12)


def test_float32_agrees_with_float64_and_keeps_dtype():
    scene = _random_scene(64, 6, 2)
    out64 = orca_step(*scene, **KW)
    scene32 = [x.float() if x.is_floating_point() else x for x in scene]
    out32 = orca_step(*scene32, **KW)
    assert out32.dtype == torch.float32
    err = (out32.double() - out64).abs().amax(-1)
    assert err.median() < 1e-5
