"""The GPU check: on CUDA the simulator gives the CPU's numbers (skipped without a GPU; `make gpu-check` runs it
with `recipes/bench_env.py --device cuda`, docs/simulator.md § GPU check).

On CUDA every piece runs its torch code (`env.orca.backend=auto` -> torch, no fused kernels), so each test
holds the CUDA result against the CPU reference: the same integers for the counter-based draws, the same
scenes and ORCA velocities to float64 rounding, and the same rollout.
"""
from __future__ import annotations

import dataclasses

import pytest
import torch

from navidiff.sim.config import EnvConfig, OrcaConfig
from navidiff.sim.core import CrowdSim
from navidiff.sim.orca import orca_step
from navidiff.sim.rng import TAG, episode_keys, uniform
from navidiff.sim.scenarios import sample_scene
from test_orca import KW, _random_scene

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (the GPU check)")


def _keys(b: int, device: str) -> torch.Tensor:
    return episode_keys(11, torch.arange(b, device=device), torch.full((b,), 2, device=device))


def test_episode_keys_and_draws_are_the_same_integers_on_cuda() -> None:
    cpu, gpu = _keys(4096, "cpu"), _keys(4096, "cuda")
    assert torch.equal(cpu, gpu.cpu())
    for dtype in (torch.float32, torch.float64):
        step = torch.arange(4096) * 7
        want = uniform(cpu, (3, 5), dtype, TAG["goal"], step, 1)
        got = uniform(gpu, (3, 5), dtype, TAG["goal"], step.cuda(), 1)
        assert got.device.type == "cuda" and torch.equal(want, got.cpu())


@pytest.mark.parametrize("scenario, num_static", [("circle_crossing", 0), ("square_crossing", 3)])
def test_scenes_on_cuda_equal_the_cpu_scenes(scenario: str, num_static: int) -> None:
    cfg = dataclasses.replace(EnvConfig(), num_humans=10, num_static=num_static, scenario=scenario)
    want = sample_scene(_keys(512, "cpu"), cfg, torch.float64, fused=False)
    got = sample_scene(_keys(512, "cuda"), cfg, torch.float64)
    for name in ("pos", "goal", "radius", "v_pref", "robot_pos", "robot_goal"):
        assert getattr(got, name).device.type == "cuda"
        assert (getattr(got, name).cpu() - getattr(want, name)).abs().max() < 1e-12, name
    assert torch.equal(got.mask.cpu(), want.mask) and torch.equal(got.is_static.cpu(), want.is_static)


def test_orca_on_cuda_equals_the_cpu_backends() -> None:
    scene = _random_scene(4096, 12, seed=3)
    want = orca_step(*scene, **KW, backend="torch")
    fused = orca_step(*scene, **KW, backend="numba")
    got = orca_step(*(t.cuda() for t in scene), **KW, backend="auto")
    assert got.device.type == "cuda"
    assert (got.cpu() - want).abs().max() < 1e-9 and (got.cpu() - fused).abs().max() < 1e-9


def test_a_cuda_rollout_follows_the_cpu_rollout() -> None:
    cfg = dataclasses.replace(EnvConfig(), num_humans=10, orca=OrcaConfig(backend="auto"))
    sims = {d: CrowdSim(cfg, 256, device=d, dtype=torch.float64, fused=False if d == "cpu" else None)
            for d in ("cpu", "cuda")}
    assert sims["cuda"].orca_backend == "torch" and not sims["cuda"].fused
    action = torch.tensor([0.5, 0.3], dtype=torch.float64).expand(256, 2)
    for d, sim in sims.items():
        key = _keys(256, d)
        sim.reset(key)
        for _ in range(60):
            sim.step(action.to(d), key)
    a, b = sims["cpu"].state, sims["cuda"].state
    assert (b.pos.cpu() - a.pos).abs().max() < 1e-9 and torch.equal(b.step_count.cpu(), a.step_count)
