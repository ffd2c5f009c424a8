"""Scene sampling: clearance, geometry of both scenarios, determinism, errors, goal re-drawing."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from navidiff.sim.config import EnvConfig
from navidiff.sim.rng import episode_keys
from navidiff.sim.scenarios import Scene, redraw_goals, sample_scene

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
BATCH = 10_000
EPS = 1e-9  # float64 round-off allowance on the distance checks


def _keys(seed: int, b: int, device: str = "cpu") -> torch.Tensor:
    """The first episodes of slots 0 .. b-1 under ``seed``."""
    slot = torch.arange(b, device=device)
    return episode_keys(seed, slot, torch.zeros_like(slot))


def _pair_gap(a: torch.Tensor, ra: torch.Tensor, b: torch.Tensor, rb: torch.Tensor) -> torch.Tensor:
    """(B, Na, Nb) boundary distance |a_i - b_j| - r_i - r_j."""
    return torch.cdist(a, b) - ra[:, :, None] - rb[:, None, :]


def _points(scene: Scene, cfg: EnvConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Starts and goals with the robot as slot 0, and their radii."""
    r_robot = torch.full_like(scene.radius[:, :1], cfg.robot.radius)
    rad = torch.cat((r_robot, scene.radius), 1)
    starts = torch.cat((scene.robot_pos[:, None], scene.pos), 1)
    goals = torch.cat((scene.robot_goal[:, None], scene.goal), 1)
    return starts, goals, rad, rad


def _off_diagonal(x: torch.Tensor) -> torch.Tensor:
    eye = torch.eye(x.shape[-1], dtype=torch.bool)
    return x[:, ~eye]


def _assert_robot(scene: Scene, cfg: EnvConfig) -> None:
    torch.testing.assert_close(scene.robot_pos.norm(dim=-1),
                               torch.full_like(scene.robot_theta, cfg.circle_radius), rtol=0, atol=1e-9)
    assert torch.equal(scene.robot_goal, -scene.robot_pos)
    heading = torch.stack((torch.cos(scene.robot_theta), torch.sin(scene.robot_theta)), -1)
    to_goal = (scene.robot_goal - scene.robot_pos) / (2 * cfg.circle_radius)
    torch.testing.assert_close(heading, to_goal, rtol=0, atol=1e-9)


def _assert_on_circle_within_noise(p: torch.Tensor, cfg: EnvConfig) -> None:
    """Some angle a has |p - R (cos a, sin a)| <= noise per axis: the noise box meets the circle."""
    noise, big_r = cfg.start_noise, cfg.circle_radius
    radial = p.norm(dim=-1)
    assert (radial - big_r).abs().max() <= noise * math.sqrt(2) + EPS
    near = (p.abs() - noise).clamp_min(0).norm(dim=-1)  # nearest point of the noise box to 0
    far = (p.abs() + noise).norm(dim=-1)
    assert (near <= big_r + EPS).all() and (far >= big_r - EPS).all()
    assert (radial - big_r).abs().max() > 0.8 * noise  # the noise is really applied


@pytest.mark.parametrize("randomize", [False, True])
def test_circle_crossing(randomize: bool) -> None:
    cfg = EnvConfig(num_humans=10, randomize_attributes=randomize)
    scene = sample_scene(_keys(0, BATCH), cfg, torch.float64)
    assert scene.pos.shape == (BATCH, 10, 2) and scene.mask.all() and not scene.is_static.any()
    _assert_robot(scene, cfg)
    assert torch.equal(scene.goal, -scene.pos)
    _assert_on_circle_within_noise(scene.pos, cfg)
    starts, goals, rad, _ = _points(scene, cfg)
    pts = torch.cat((starts, goals), 1)
    pr = torch.cat((rad, rad), 1)
    gap = _pair_gap(pts, pr, pts, pr)
    k = starts.shape[1]
    own = torch.eye(k, dtype=torch.bool).repeat(2, 2)  # an agent with itself / its own goal
    min_gap = gap[:, ~own].min().item()
    print(f"circle crossing, randomize={randomize}: min start/goal boundary gap {min_gap:.4f}")
    assert min_gap >= cfg.placement_clearance - EPS
    if randomize:
        lo, hi = cfg.radius_range
        assert scene.radius.min() >= lo and scene.radius.max() <= hi and scene.radius.std() > 0.05
        lo, hi = cfg.v_pref_range
        assert scene.v_pref.min() >= lo and scene.v_pref.max() <= hi and scene.v_pref.std() > 0.2
    else:
        assert (scene.radius == cfg.human_radius).all() and (scene.v_pref == cfg.human_v_pref).all()


def test_static_obstacles() -> None:
    cfg = EnvConfig(num_humans=10, num_static=4, randomize_attributes=True)
    scene = sample_scene(_keys(1, BATCH), cfg, torch.float64)
    assert scene.pos.shape == (BATCH, 14, 2)
    assert not scene.is_static[:, :10].any() and scene.is_static[:, 10:].all()
    st = scene.is_static
    assert torch.equal(scene.goal[st], scene.pos[st]) and (scene.v_pref[st] == 0).all()
    assert (scene.v_pref[~st] >= 0.5).all()
    assert scene.pos[st].abs().max() <= cfg.circle_radius - 1
    assert torch.equal(scene.goal[~st], -scene.pos[~st])
    starts, goals, rad, _ = _points(scene, cfg)
    pts, pr = torch.cat((starts, goals), 1), torch.cat((rad, rad), 1)
    gap = _pair_gap(starts[:, 11:], rad[:, 11:], pts, pr)  # every static obstacle vs everything
    k = starts.shape[1]
    own = torch.eye(k, dtype=torch.bool)[11:].repeat(1, 2)
    assert gap[:, ~own].min() >= cfg.placement_clearance - EPS


def test_square_crossing() -> None:
    cfg = EnvConfig(num_humans=10, scenario="square_crossing")
    scene = sample_scene(_keys(2, BATCH), cfg, torch.float64)
    _assert_robot(scene, cfg)
    half = cfg.square_width / 2
    assert scene.pos.abs().max() <= half and scene.goal.abs().max() <= half
    assert (scene.pos[..., 0] * scene.goal[..., 0] <= 0).all()  # start and goal on opposite sides
    assert (scene.pos[..., 0] > 0).float().mean().sub(0.5).abs() < 0.02
    starts, goals, rad, _ = _points(scene, cfg)
    for pts in (starts, goals):  # CrowdNav: starts against starts, goals against goals
        gap = _off_diagonal(_pair_gap(pts, rad, pts, rad))
        assert gap.min() >= cfg.placement_clearance - EPS


def test_seeds_are_reproducible() -> None:
    cfg = EnvConfig(num_humans=5, num_static=2, randomize_attributes=True)
    a, b = (sample_scene(_keys(7, 64), cfg, torch.float32) for _ in range(2))
    c = sample_scene(_keys(8, 64), cfg, torch.float32)
    for f in dataclasses.fields(Scene):
        assert torch.equal(getattr(a, f.name), getattr(b, f.name)), f.name
    assert not torch.equal(a.pos, c.pos) and not torch.equal(a.robot_pos, c.robot_pos)


def test_impossible_scene_raises() -> None:
    cfg = EnvConfig(num_humans=60, circle_radius=2.0, max_placement_rounds=20)
    with pytest.raises(ValueError, match="cannot be placed") as err:
        sample_scene(_keys(0, 4), cfg, torch.float32)
    msg = str(err.value)
    assert "env.num_humans=60" in msg and "env.circle_radius=2.0" in msg
    with pytest.raises(ValueError, match="env.scenario"):
        sample_scene(_keys(0, 4), EnvConfig(scenario="spiral"), torch.float32)


@pytest.mark.parametrize("scenario", ["circle_crossing", "square_crossing"])
def test_redraw_goals(scenario: str) -> None:
    cfg = EnvConfig(num_humans=10, num_static=3, scenario=scenario, randomize_attributes=True)
    b = 2000
    key = _keys(3, b)
    scene = sample_scene(key, cfg, torch.float64)
    mask = scene.mask.clone()
    mask[:, 9] = False  # one padded slot: zero state, never touched
    pos = torch.where(mask[..., None], scene.pos, 0.0)
    goal = torch.where(mask[..., None], scene.goal, 0.0)
    radius = torch.where(mask, scene.radius, 0.0)
    which = torch.rand(b, 13, generator=torch.Generator().manual_seed(3)) < 0.5  # flags static obstacles, pads too
    new = redraw_goals(key, torch.full((b,), 7), cfg, pos, goal, radius, mask, scene.is_static, which,
                       robot_pos=scene.robot_pos, robot_goal=scene.robot_goal)
    changed = (new != goal).any(-1)
    eligible = which & mask & ~scene.is_static
    assert not changed[~eligible].any()  # only flagged real humans move their goal
    assert changed[eligible].float().mean() > 0.99  # the rest kept theirs after failing
    if scenario == "circle_crossing":
        _assert_on_circle_within_noise(new[changed], cfg)
    else:
        assert (new[changed][:, 0] * pos[changed][:, 0] <= 0).all()
    # every new goal keeps the clearance to all other agents' positions and final goals, robot too
    r_robot = torch.full((b, 1), cfg.robot.radius, dtype=torch.float64)
    pts = torch.cat((pos, new, scene.robot_pos[:, None], scene.robot_goal[:, None]), 1)
    ok = torch.cat((mask, mask, torch.ones(b, 2, dtype=torch.bool)), 1)
    pr = torch.cat((radius, radius, r_robot, r_robot), 1)
    gap = _pair_gap(new, radius, pts, pr)
    own = torch.eye(13, dtype=torch.bool).repeat(1, 2)
    own = torch.cat((own, torch.zeros(13, 2, dtype=torch.bool)), 1)
    relevant = changed[:, :, None] & ok[:, None, :] & ~own
    assert gap[relevant].min() >= cfg.placement_clearance - EPS
    assert torch.equal(goal, torch.where(mask[..., None], scene.goal, 0.0))  # input not modified


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_and_device(device: str, dtype: torch.dtype) -> None:
    cfg = EnvConfig(num_humans=5, num_static=1)
    scene = sample_scene(_keys(0, 16, device), cfg, dtype)
    for f in dataclasses.fields(Scene):
        t = getattr(scene, f.name)
        assert t.device.type == device, f.name
        assert t.dtype == (torch.bool if f.name in ("is_static", "mask") else dtype), f.name
    which = torch.ones_like(scene.mask)
    step = torch.ones(16, dtype=torch.int64, device=device)
    new = redraw_goals(_keys(1, 16, device), step, cfg, scene.pos, scene.goal, scene.radius, scene.mask,
                       scene.is_static, which)
    assert new.dtype == dtype and new.device.type == device
    # the episode keys give the same scene on every device (integer hashing; cos / sin within rounding)
    ref = sample_scene(_keys(0, 16), cfg, dtype)
    torch.testing.assert_close(scene.pos.cpu(), ref.pos, rtol=0, atol=1e-5 if dtype == torch.float32 else 1e-12)


@pytest.mark.parametrize("scenario", ["circle_crossing", "square_crossing"])
def test_a_scene_depends_on_its_episode_key_alone(scenario: str) -> None:
    """Rows of one batch, a smaller batch, a shuffled batch and single-row calls give the same scenes,
    and so do goal re-draws: a scene is a function of its key, not of the batch around it."""
    cfg = EnvConfig(num_humans=10, num_static=2, scenario=scenario, randomize_attributes=True)
    key = _keys(11, 40)
    full = sample_scene(key, cfg, torch.float64)
    perm = torch.randperm(40, generator=torch.Generator().manual_seed(0))
    shuffled = sample_scene(key[perm], cfg, torch.float64)
    few = sample_scene(key[[5, 17]], cfg, torch.float64)
    one = sample_scene(key[17:18], cfg, torch.float64)
    for f in dataclasses.fields(Scene):
        x = getattr(full, f.name)
        assert torch.equal(getattr(shuffled, f.name), x[perm]), f.name
        assert torch.equal(getattr(few, f.name), x[[5, 17]]), f.name
        assert torch.equal(getattr(one, f.name), x[17:18]), f.name
    which = torch.ones_like(full.mask)
    step = torch.arange(40)
    args = (full.pos, full.goal, full.radius, full.mask, full.is_static, which)
    new = redraw_goals(key, step, cfg, *args, robot_pos=full.robot_pos, robot_goal=full.robot_goal)
    sub = redraw_goals(key[perm], step[perm], cfg, *(a[perm] for a in args), robot_pos=full.robot_pos[perm],
                       robot_goal=full.robot_goal[perm])
    assert torch.equal(sub, new[perm])
    later = redraw_goals(key, step + 1, cfg, *args, robot_pos=full.robot_pos, robot_goal=full.robot_goal)
    assert not torch.equal(later, new)  # another step, other draws
