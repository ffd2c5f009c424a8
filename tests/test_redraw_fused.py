"""The fused (Numba) goal re-draw against the torch reference of navidiff.sim.scenarios.redraw_goals."""
from __future__ import annotations

import pytest
import torch

from conftest import first_keys
from navidiff.sim.config import EnvConfig
from navidiff.sim.scenarios import redraw_goals, sample_scene
from navidiff.sim.scenarios_numba import available


def test_the_fused_kernels_are_available() -> None:
    assert available()  # numba is a pinned dependency: without it every comparison below would be vacuous


@pytest.mark.parametrize("scenario", ["circle_crossing", "square_crossing"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_redraw_matches_the_torch_path(scenario, dtype) -> None:
    cfg = EnvConfig(num_humans=10, num_static=2, scenario=scenario, randomize_attributes=True)
    b = 3000
    key = first_keys(21, b)
    scene = sample_scene(key, cfg, dtype)
    mask = scene.mask.clone()
    mask[:, 9] = False
    which = torch.rand(b, 12, generator=torch.Generator().manual_seed(1)) < 0.6
    args = (cfg, scene.pos, scene.goal, scene.radius, mask, scene.is_static, which)
    kw = dict(robot_pos=scene.robot_pos, robot_goal=scene.robot_goal)
    step = torch.arange(b) % 37
    ref = redraw_goals(key, step, *args, **kw, fused=False)
    got = redraw_goals(key, step, *args, **kw, fused=True)
    assert got.dtype == dtype
    changed_ref, changed_got = (ref != scene.goal).any(-1), (got != scene.goal).any(-1)
    same = (changed_ref == changed_got).all(-1) & ((got - ref).abs().amax((-1, -2)) < 1e-4)
    # float64: every env identical to rounding; float32: a candidate on a clearance boundary may flip
    floor = 1.0 if dtype == torch.float64 else 0.999
    assert same.double().mean() >= floor
    if dtype == torch.float64:
        assert (got - ref).abs().max() < 1e-12
    assert changed_ref.sum() > 0.5 * (which & mask & ~scene.is_static).sum()  # most flagged humans moved


@pytest.mark.parametrize("scenario", ["circle_crossing", "square_crossing"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_scenes_match_the_torch_sampler(scenario, dtype) -> None:
    import dataclasses

    from navidiff.sim.scenarios import Scene

    cfg = EnvConfig(num_humans=10, num_static=2, scenario=scenario, randomize_attributes=True)
    key = first_keys(4, 2000)
    ref, got = sample_scene(key, cfg, dtype, fused=False), sample_scene(key, cfg, dtype, fused=True)
    tol = 1e-12 if dtype == torch.float64 else 1e-5
    for f in dataclasses.fields(Scene):
        a, b = getattr(ref, f.name), getattr(got, f.name)
        assert a.dtype == b.dtype and a.shape == b.shape, f.name
        if a.dtype == torch.bool:
            assert torch.equal(a, b), f.name
        else:  # float32: a candidate on the clearance boundary may flip in a rare env
            same = ((a - b).abs().reshape(a.shape[0], -1) <= tol).all(-1).double().mean()
            assert same >= (1.0 if dtype == torch.float64 else 0.998), f.name


def test_fused_sampler_names_the_agent_that_cannot_be_placed() -> None:
    cfg = EnvConfig(num_humans=60, circle_radius=2.0, max_placement_rounds=20)
    msgs = []
    for fused in (False, True):
        with pytest.raises(ValueError, match="cannot be placed") as err:
            sample_scene(first_keys(0, 4), cfg, torch.float32, fused=fused)
        msgs.append(str(err.value))
    assert msgs[0] == msgs[1]
