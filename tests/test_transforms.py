"""Robot-centric frame (hand cases, invariances) and history window (content, resets, specs)."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from navidiff.envs.factory import HISTORY_KEYS, make_env, make_env_config
from navidiff.envs.transforms import HistoryTransform, RobotCentricTransform, hist_key, robot_centric
from navidiff.keys import AGENT_MASK, AGENTS, AGENTS_RC, RESET, ROBOT_RC, ROBOT_STATE

T = 4


def _close(a: torch.Tensor, b: torch.Tensor) -> None:
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)


def _norm(x: torch.Tensor) -> torch.Tensor:
    return torch.linalg.vector_norm(x, dim=-1)


def _robot(px: float, py: float, vx: float, vy: float, gx: float, gy: float, theta: float) -> torch.Tensor:
    return torch.tensor([[px, py, vx, vy, 0.3, gx, gy, 1.0, theta]])


def test_hand_case_goal_becomes_plus_x() -> None:
    robot = _robot(1.0, 1.0, 0.0, 0.5, 1.0, 5.0, math.pi / 2)  # facing its goal straight up
    agents = torch.tensor([[[1.0, 3.0, 1.0, 0.0, 0.4],  # ahead, walking to the robot's right
                            [0.0, 1.0, 0.0, 0.0, 0.3],  # on the robot's left
                            [0.0, 0.0, 0.0, 0.0, 0.0]]])  # padding
    mask = torch.tensor([[True, True, False]])
    td = TensorDict({ROBOT_STATE: robot, AGENTS: agents, AGENT_MASK: mask}, batch_size=[1])
    td = RobotCentricTransform()(td)
    r, a = td[ROBOT_RC][0], td[AGENTS_RC][0]
    # [dg, v_pref, theta', radius, vx', vy', cos, sin, |v|]
    _close(r, torch.tensor([4.0, 1.0, 0.0, 0.3, 0.5, 0.0, 1.0, 0.0, 0.5]))
    # [px', py', vx', vy', radius, da, radius_sum]
    _close(a[0], torch.tensor([2.0, 0.0, 0.0, -1.0, 0.4, 2.0, 0.7]))
    _close(a[1], torch.tensor([0.0, 1.0, 0.0, 0.0, 0.3, 1.0, 0.6]))
    assert torch.equal(a[2], torch.zeros(7))


def test_heading_relative_to_goal_and_holonomic_zero() -> None:
    robot = _robot(0.0, 0.0, 0.0, 0.0, 0.0, 2.0, math.pi)  # goal up, facing -x: 90 deg to the left
    agents = torch.zeros(1, 1, 5)
    r, _ = robot_centric(robot, agents, None, use_heading=True)
    assert math.isclose(float(r[0, 2]), math.pi / 2, abs_tol=1e-6)
    robot[0, 8] = -math.pi / 2 - 3.0  # wraps into [-pi, pi)
    r, _ = robot_centric(robot, agents, None, use_heading=True)
    theta = float(r[0, 2])
    assert -math.pi <= theta < math.pi
    assert math.isclose(theta, -math.pi - 3.0 + 2 * math.pi, abs_tol=1e-6)
    r, _ = robot_centric(robot, agents, None, use_heading=False)
    assert float(r[0, 2]) == 0.0 and float(r[0, 6]) == 1.0 and float(r[0, 7]) == 0.0


def _random_scene(gen: torch.Generator, b: int = 64, n: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    robot = torch.randn(b, 9, generator=gen, dtype=torch.float64) * 4
    robot[:, 4] = 0.3
    robot[:, 7] = 1.0
    agents = torch.randn(b, n, 5, generator=gen, dtype=torch.float64) * 4
    agents[..., 4] = agents[..., 4].abs() * 0.1 + 0.2
    return robot, agents


def test_distances_and_speeds_invariant() -> None:
    robot, agents = _random_scene(torch.Generator().manual_seed(0))
    r, a = robot_centric(robot, agents, None)
    torch.testing.assert_close(r[:, 0], _norm(robot[:, 5:7] - robot[:, 0:2]))
    torch.testing.assert_close(_norm(r[:, 4:6]), _norm(robot[:, 2:4]))
    rel = agents[..., :2] - robot[:, None, :2]
    torch.testing.assert_close(_norm(a[..., :2]), _norm(rel))
    torch.testing.assert_close(a[..., 5], _norm(rel))
    p_rc, p = a[..., :2], agents[..., :2]
    torch.testing.assert_close(torch.cdist(p_rc, p_rc), torch.cdist(p, p))
    torch.testing.assert_close(_norm(a[..., 2:4]), _norm(agents[..., 2:4]))
    torch.testing.assert_close(a[..., 6], agents[..., 4] + 0.3)


def test_invariant_to_world_rotation_and_translation() -> None:
    gen = torch.Generator().manual_seed(1)
    robot, agents = _random_scene(gen)
    phi, shift = 0.7, torch.tensor([3.0, -2.0], dtype=torch.float64)
    c, s = math.cos(phi), math.sin(phi)
    rot = torch.tensor([[c, -s], [s, c]], dtype=torch.float64)
    robot2, agents2 = robot.clone(), agents.clone()
    for sl in (slice(0, 2), slice(5, 7)):
        robot2[:, sl] = robot[:, sl] @ rot.T + shift
    robot2[:, 2:4] = robot[:, 2:4] @ rot.T
    robot2[:, 8] = robot[:, 8] + phi
    agents2[..., 0:2] = agents[..., 0:2] @ rot.T + shift
    agents2[..., 2:4] = agents[..., 2:4] @ rot.T
    for a_out, b_out in zip(robot_centric(robot, agents, None), robot_centric(robot2, agents2, None)):
        torch.testing.assert_close(a_out, b_out)


@pytest.fixture(scope="module")
def tiny_env():
    cfg = make_env_config(["env=tiny", f"history={T}", "batch_size=5", "seed=3"])
    return make_env(cfg)


def test_check_env_specs(tiny_env) -> None:
    check_env_specs(tiny_env)
    td = tiny_env.rollout(8, break_when_any_done=False)
    assert tiny_env.full_observation_spec.is_in(td[:, -1]["next"].select(*tiny_env.observation_keys))
    n = tiny_env.base_env.cfg.num_agents
    assert td["next", "hist", AGENTS_RC].shape == (5, 8, T, n, 7)
    assert td["next", "hist", ROBOT_RC].shape == (5, 8, T, 9)


VARIANTS = [["env.robot.kinematics=unicycle", "history=1"], ["history=0"], ["env=square", "dtype=float64"]]


@pytest.mark.parametrize("overrides", VARIANTS)
def test_check_env_specs_variants(overrides: list[str]) -> None:
    env = make_env(make_env_config(["env=tiny", "batch_size=3", *overrides]))
    check_env_specs(env)


def test_env_robot_centric_matches_function(tiny_env) -> None:
    td = tiny_env.reset()
    r, a = robot_centric(td[ROBOT_STATE], td[AGENTS], td[AGENT_MASK], use_heading=False)
    torch.testing.assert_close(td[ROBOT_RC], r)
    torch.testing.assert_close(td[AGENTS_RC], a)
    # goal direction is +x: the rotated goal offset is (dg, 0)
    g = td[ROBOT_STATE][:, 5:7] - td[ROBOT_STATE][:, 0:2]
    assert torch.allclose(td[ROBOT_RC][:, 0], _norm(g))


def test_history_content_matches_raw_frames(tiny_env) -> None:
    """Reference: slide a window over the raw frames, re-filling it with the reset frame."""
    steps = 30  # > 20-step time limit: every env resets at least once
    td = tiny_env.rollout(steps, break_when_any_done=False)
    for key in HISTORY_KEYS:
        hk = hist_key(key)
        window = td[:, 0][key].unsqueeze(1).expand(-1, T, *td[:, 0][key].shape[1:])
        assert torch.equal(td[:, 0][hk], window)
        for t in range(steps):
            window = torch.cat([window[:, 1:], td[:, t]["next", key].unsqueeze(1)], dim=1)
            assert torch.equal(td[:, t]["next", *hk], window), (key, t)
            if t + 1 < steps:
                done = td[:, t]["next", "done"].reshape(-1)
                fresh = td[:, t + 1][key].unsqueeze(1).expand_as(window)
                window = torch.where(done.view(-1, *[1] * (window.ndim - 1)), fresh, window)
                assert torch.equal(td[:, t + 1][hk], window), (key, t)
    assert td["next", "done"].any()


def test_history_partial_reset(tiny_env) -> None:
    td = tiny_env.reset()
    action = torch.full((5, 2), 0.5)
    for _ in range(3):
        td = step_mdp(tiny_env.step(td.set("action", action)))
    before = td["hist", ROBOT_RC].clone()
    assert not torch.equal(before[:, 0], before[:, -1])  # the window moved
    mask = torch.tensor([True, False, True, False, False]).unsqueeze(-1)
    out = tiny_env.reset(td.clone().set(RESET, mask))
    after = out["hist", ROBOT_RC]
    torch.testing.assert_close(after[~mask[:, 0]], before[~mask[:, 0]])
    fresh = out[ROBOT_RC][mask[:, 0]].unsqueeze(1).expand(-1, T, -1)
    assert torch.equal(after[mask[:, 0]], fresh)
    assert torch.equal(out["hist", AGENTS_RC][:, -1], out[AGENTS_RC])


def test_history_transform_direct_partial_reset() -> None:
    """`_reset` with the old window at hand re-fills only the masked rows."""
    h = HistoryTransform(3, ["x"])
    old = torch.arange(12.0).reshape(2, 3, 2)
    src = TensorDict({"hist": {"x": old}, RESET: torch.tensor([[True], [False]])}, batch_size=[2])
    out = h._reset(src, TensorDict({"x": torch.full((2, 2), -1.0)}, batch_size=[2]))
    assert torch.equal(out["hist", "x"][0], torch.full((3, 2), -1.0))
    assert torch.equal(out["hist", "x"][1], old[1])
    with pytest.raises(ValueError, match="T=0"):
        HistoryTransform(0, ["x"])
