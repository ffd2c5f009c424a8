"""The fused ORCA kernel (env.orca.backend=numba) against the torch reference and RVO2's recordings.

The hand-computed cases of tests/test_orca.py run on both backends there."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from conftest import first_keys
from navidiff.policies.factory import make_orca_policy
from navidiff.sim.config import EnvConfig, OrcaConfig
from navidiff.sim.core import CrowdSim
from navidiff.sim.orca import _lp2, orca_lines, orca_neighbours, orca_step, resolve_backend
from navidiff.sim.validate import validate_env_config
from test_orca import KW, _load, _random_scene

ARGS = ("positions", "velocities", "pref_velocities", "radius", "max_speed", "mask")


@pytest.fixture(scope="module", params=["orca_vectors", "orca_vectors_randattr"])
def recorded(request):
    case = _load(request.param)
    args = [case[k] for k in ARGS]
    torch_out = orca_step(*args, **case["kw"], backend="torch")
    numba_out = orca_step(*args, **case["kw"], backend="numba")
    return case, torch_out, numba_out


def test_recorded_rvo2_steps_equal_the_torch_path(recorded):
    case, torch_out, numba_out = recorded
    # measured: 1.0e-13 / 2.1e-14; torch's CPU sqrt is not correctly rounded (1.4 % of float64
    # values differ by an ulp from IEEE sqrt), the kernel's is, so the paths differ at rounding level
    assert (numba_out - torch_out).abs().max() < 1e-12
    err = (numba_out - case["target"]).abs().amax(-1)[case["mask"]]
    assert err.median() < 1e-7  # 2.3e-8 / 2.4e-8 measured, as the torch path
    assert (err <= 1e-4).double().mean() >= 0.9998  # 0.99990 / 0.99996 measured, as the torch path


def test_recorded_lp3_and_colliding_agents_are_covered_and_equal(recorded):
    case, torch_out, numba_out = recorded
    pos, mask, kw = case["positions"], case["mask"], case["kw"]
    idx, valid = orca_neighbours(pos, mask, neighbor_dist=kw["neighbor_dist"], max_neighbors=kw["max_neighbors"])
    lines = orca_lines(pos, case["velocities"], case["radius"], idx, valid, time_horizon=kw["time_horizon"], dt=kw["dt"])
    b, n, k = valid.shape
    pref = case["pref_velocities"].reshape(-1, 2)
    _, _, fail = _lp2(lines, case["max_speed"].reshape(-1), pref[:, 0], pref[:, 1], False, k)
    lp3 = (fail < k).reshape(b, n) & mask
    colliding = ((pos.unsqueeze(-3) - pos.unsqueeze(-2)).norm(dim=-1)
                 <= case["radius"].unsqueeze(-1) + case["radius"].unsqueeze(-2))
    colliding = (colliding & ~torch.eye(n, dtype=torch.bool)).any(-1) & mask
    for sel in (lp3, colliding):
        assert sel.sum() > 20
        assert (numba_out[sel] - torch_out[sel]).abs().max() < 1e-12


@pytest.mark.parametrize("n, max_neighbors", [(1, -1), (2, -1), (7, -1), (12, -1), (12, 3), (12, 1)])
def test_random_scenes_equal_the_torch_path_float64(n, max_neighbors):
    scene = _random_scene(512, n, seed=10 + n)
    kw = dict(KW, max_neighbors=max_neighbors)
    ref = orca_step(*scene, **kw, backend="torch")
    out = orca_step(*scene, **kw, backend="numba")
    assert out.dtype == torch.float64 and out.shape == ref.shape
    assert (out - ref).abs().max() < 1e-9  # measured <= 2e-11 (ulp differences through the programs)
    assert (out[~scene[-1]] == 0).all()


def test_float32_keeps_dtype_and_matches_to_rounding():
    scene = [x.float() if x.is_floating_point() else x for x in _random_scene(2048, 11, seed=5)]
    ref = orca_step(*scene, **KW, backend="torch")
    out = orca_step(*scene, **KW, backend="numba")
    assert out.dtype == torch.float32
    d = (out - ref).abs().amax(-1)[scene[-1]]
    # float32 programs are ill-conditioned for a few agents (near-parallel lines): an ulp of sqrt
    # can move the solution; measured 76 % bit-equal, 0.19 % beyond 1e-5
    assert (d == 0).double().mean() >= 0.7
    assert (d <= 1e-5).double().mean() >= 0.995


def test_env_trajectories_agree_between_backends():
    sims, gens = {}, {}
    for backend in ("torch", "numba"):
        cfg = dataclasses.replace(EnvConfig(), num_humans=10, orca=OrcaConfig(backend=backend))
        sims[backend], gens[backend] = CrowdSim(cfg, 16, dtype=torch.float64), first_keys(0, 16)
        sims[backend].reset(gens[backend])
        assert sims[backend].orca_backend == backend
    action = torch.full((16, 2), 0.3, dtype=torch.float64)
    for _ in range(50):
        for backend, sim in sims.items():
            sim.step(action, gens[backend])
    # 50 steps of 16 crowds in float64: measured 3e-12 (rounding, amplified by the crowd's dynamics)
    assert (sims["torch"].state.pos - sims["numba"].state.pos).abs().max() < 1e-9


@pytest.mark.parametrize("visible, num_static, dtype", [(False, 0, torch.float64), (True, 3, torch.float64),
                                                       (False, 2, torch.float32), (True, 0, torch.float32)])
def test_crowd_kernel_equals_the_torch_human_step(visible, num_static, dtype):
    """`CrowdSim.human_velocities` through `crowd_velocities_numba` (preferred velocities, padded radii, the
    visible robot as an extra agent, zeros for static and padded agents, all in one kernel) against the torch
    lines around `orca_step`, state by state along a 40-step rollout."""
    base = dataclasses.replace(EnvConfig(), num_humans=10, num_static=num_static,
                               robot=dataclasses.replace(EnvConfig().robot, visible=visible))
    ref, fused = (CrowdSim(dataclasses.replace(base, orca=OrcaConfig(backend=b)), 64, dtype=dtype)
                  for b in ("torch", "numba"))
    keys = first_keys(3, 64)
    ref.reset(keys)
    action = torch.tensor([0.4, -0.2], dtype=dtype).expand(64, 2)
    moved = 0
    for _ in range(40):
        s = ref.state
        want, got = ref.human_velocities(s), fused.human_velocities(s)
        assert got.dtype == dtype and got.shape == want.shape
        still = ~(s.mask & ~s.is_static)
        assert (got[still] == 0).all()
        d = (got - want).abs().amax(-1)
        live = d[~still]
        if dtype == torch.float64:
            assert live.max() < 1e-12  # measured <= 3.4e-15 (sqrt rounding), 96 % bit-equal
        else:  # measured: 82-83 % bit-equal, >= 99.8 % within 1e-5 at every step, max 2.8e-5
            assert (live == 0).double().mean() >= 0.75
            assert (live <= 1e-5).double().mean() >= 0.995 and live.max() < 1e-3
        moved += int((got.norm(dim=-1) > 0).sum())
        ref.step(action, keys)
    assert moved > 64 * 10 * 30  # the humans were walking, not all stopped


def test_backend_choice_and_errors():
    assert resolve_backend("auto", "cpu") == "numba"
    assert resolve_backend("auto", "cuda") == "torch"
    assert resolve_backend("torch", "cuda") == "torch"
    with pytest.raises(ValueError, match=r"env.orca.backend='numba'.*CPU only.*cuda"):
        resolve_backend("numba", "cuda")
    with pytest.raises(ValueError, match=r"env.orca.backend='triton': expected one of torch, numba, auto"):
        CrowdSim(dataclasses.replace(EnvConfig(), orca=OrcaConfig(backend="triton")), 2)
    with pytest.raises(ValueError, match=r"env.orca.backend='fast': unknown ORCA backend; allowed: 'torch', 'numba'"):
        validate_env_config(dataclasses.replace(EnvConfig(), orca=OrcaConfig(backend="fast")))
    with pytest.raises(ValueError, match=r"policy.backend='C\+\+'"):
        make_orca_policy(EnvConfig(), backend="C++")
