"""Hand-built behaviour of the simulator step: kinematics, collisions, rewards, goals, visibility."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from conftest import first_keys
from navidiff import keys
from navidiff.sim.collision import pairwise_swept_distance, pre_step_distance, swept_distance
from navidiff.sim.config import EnvConfig, RewardConfig, RobotConfig
from navidiff.sim.core import CrowdSim
from navidiff.sim.kinematics import holonomic, robot_velocity, unicycle
from navidiff.sim.rewards import compute_reward, reward_preset
from navidiff.sim.state import CrowdState

REPO = Path(__file__).resolve().parents[1]
F64 = torch.float64


def t(x: object, dtype: torch.dtype = F64) -> torch.Tensor:
    return torch.tensor(x, dtype=dtype)


def place(
    sim: CrowdSim,
    robot_pos: list[float],
    robot_goal: list[float],
    pos: list[list[float]],
    goal: list[list[float]],
    is_static: list[bool],
    radius: float = 0.3,
) -> None:
    """Overwrite the state of every env of ``sim`` with one hand-built scene."""
    b, f = sim.batch_size, dict(dtype=sim.dtype)
    st = CrowdState.zeros(b, len(pos), dtype=sim.dtype)
    st.robot_pos = t(robot_pos, **f).expand(b, 2).clone()
    st.robot_goal = t(robot_goal, **f).expand(b, 2).clone()
    st.robot_radius = torch.full((b,), sim.cfg.robot.radius, **f)
    st.robot_v_pref = torch.full((b,), sim.cfg.robot.v_pref, **f)
    st.pos = t(pos, **f).expand(b, -1, 2).clone()
    st.goal = t(goal, **f).expand(b, -1, 2).clone()
    st.radius = torch.full((b, len(pos)), radius, **f)
    st.is_static = torch.tensor(is_static).expand(b, -1).clone()
    st.v_pref = torch.where(st.is_static, 0.0, torch.full_like(st.radius, sim.cfg.human_v_pref))
    st.mask = torch.ones(b, len(pos), dtype=torch.bool)
    sim.state = st


def make_sim(dtype: torch.dtype = F64, batch: int = 1, **fields: object) -> CrowdSim:
    return CrowdSim(dataclasses.replace(EnvConfig(), **fields), batch, dtype=dtype)




# --- kinematics ----------------------------------------------------------------------------------
def test_holonomic_norm_clip_and_heading() -> None:
    vel, theta = holonomic(t([[3.0, 4.0], [0.3, 0.0], [0.0, 0.0]]), t([1.0, 1.0, 1.0]), t([0.0, 0.0, 0.7]))
    torch.testing.assert_close(vel, t([[0.6, 0.8], [0.3, 0.0], [0.0, 0.0]]))
    torch.testing.assert_close(theta, t([math.atan2(0.8, 0.6), 0.0, 0.7]))  # standing keeps heading


def test_unicycle_hand_case() -> None:
    # theta 0, v 0.5, omega pi/2 for dt 0.25: turn to pi/8 first, then move along it
    vel, theta = unicycle(t([[0.5, math.pi / 2]]), t([1.0]), t([0.0]), max_angular_speed=math.pi, dt=0.25)
    torch.testing.assert_close(theta, t([math.pi / 8]))
    torch.testing.assert_close(vel, t([[0.5 * math.cos(math.pi / 8), 0.5 * math.sin(math.pi / 8)]]))
    # clipping: v to [0, v_pref], omega to +-max; heading wraps to (-pi, pi]
    vel, theta = unicycle(
        t([[2.0, 10.0], [-1.0, -10.0]]), t([1.0, 1.0]), t([3.0, 0.0]), max_angular_speed=math.pi, dt=0.25
    )
    wrapped = 3.0 + math.pi / 4 - 2 * math.pi
    torch.testing.assert_close(theta, t([wrapped, -math.pi / 4]))
    torch.testing.assert_close(vel, t([[math.cos(wrapped), math.sin(wrapped)], [0.0, 0.0]]))


def test_unicycle_in_sim_moves_along_new_heading() -> None:
    sim = make_sim(robot=RobotConfig(kinematics="unicycle"))
    place(sim, [0.0, 0.0], [5.0, 5.0], [[50.0, 50.0]], [[50.0, 50.0]], [True])
    sim.step(t([[1.0, math.pi]]), first_keys(0, sim.batch_size))  # theta 0 -> pi/4, then 0.25 m along it
    s = 0.25 / math.sqrt(2)
    torch.testing.assert_close(sim.state.robot_pos, t([[s, s]]))
    torch.testing.assert_close(sim.state.robot_theta, t([math.pi / 4]))
    with pytest.raises(ValueError, match="env.robot.kinematics"):
        robot_velocity(RobotConfig(kinematics="car"), t([[0.0, 0.0]]), t([1.0]), t([0.0]), 0.25)


# --- collision -----------------------------------------------------------------------------------
def test_swept_distance_crossing_pair_hand_computed() -> None:
    # Robot from (0, 0) with (1, 0); human from (2, 1) with (-1, 0). Relative d = (2, 1),
    # w = (-2, 0): closest at t* = -d.w/|w|^2 = 1 s, both at x = 1, centre distance 1.
    args = (t([[0.0, 0.0]]), t([[1.0, 0.0]]), t([0.3]), t([[[2.0, 1.0]]]), t([[[-1.0, 0.0]]]), t([[0.3]]))
    torch.testing.assert_close(pairwise_swept_distance(*args, dt=1.5), t([[1.0 - 0.6]]))
    # the interval ends before t*: clamp to dt = 0.5, positions (0.5, 0) and (1.5, 1)
    torch.testing.assert_close(pairwise_swept_distance(*args, dt=0.5), t([[math.sqrt(2.0) - 0.6]]))
    # receding pair: t* < 0 clamps to 0, the pre-step distance
    away = (args[0], t([[-1.0, 0.0]]), args[2], args[3], t([[1.0, 0.0]]), args[5])
    torch.testing.assert_close(pairwise_swept_distance(*away, dt=1.0), t([[math.sqrt(5.0) - 0.6]]))
    # the same crossing through the simulator (a lone ORCA human walks at its preferred velocity)
    sim = make_sim(time_step=1.5, num_humans=1, goal_change_interval=0.0, end_goal_change_prob=0.0)
    place(sim, [0.0, 0.0], [10.0, 0.0], [[2.0, 1.0]], [[-30.0, 1.0]], [False])
    res = sim.step(t([[1.0, 0.0]]), first_keys(0, sim.batch_size))
    torch.testing.assert_close(sim.state.vel, t([[[-1.0, 0.0]]]))
    torch.testing.assert_close(res.d_min, t([0.4]))
    assert not res.terminated.item()


def test_masked_agents_ignored_and_empty_is_inf() -> None:
    rp, rv, rr = t([[0.0, 0.0]]), t([[0.0, 0.0]]), t([0.3])
    pos, vel, rad = t([[[0.5, 0.0], [3.0, 0.0]]]), torch.zeros(1, 2, 2, dtype=F64), t([[0.3, 0.3]])
    mask = torch.tensor([[False, True]])
    torch.testing.assert_close(swept_distance(rp, rv, rr, pos, vel, rad, mask, 0.25), t([2.4]))
    none = torch.zeros(1, 2, dtype=torch.bool)
    assert torch.isinf(pre_step_distance(rp, rr, pos, rad, none)).all()
    d = pre_step_distance(rp, rr, pos, rad, torch.ones(1, 2, dtype=torch.bool))
    torch.testing.assert_close(d, t([-0.1]))


@pytest.mark.parametrize("mode", ["swept", "pre_step"])
def test_robot_into_static_human_collides_on_the_expected_step(mode: str) -> None:
    # Static human at (2, 0), both radii 0.3, robot at 1 m/s along +x, dt 0.25: the boundary
    # distance at time s is 1.4 - s. Step k covers s in [0.25 (k-1), 0.25 k].
    # swept: min over step k is 1.4 - 0.25 k < 0  <=>  k > 5.6  -> k = 6.
    # pre_step: distance at the start of step k is 1.4 - 0.25 (k-1) < 0  <=>  k > 6.6 -> k = 7.
    expected = 6 if mode == "swept" else 7
    sim = make_sim(collision_check=mode, num_humans=0, num_static=1)
    place(sim, [0.0, 0.0], [10.0, 0.0], [[2.0, 0.0]], [[2.0, 0.0]], [True])
    for k in range(1, 10):
        res = sim.step(t([[1.0, 0.0]]), first_keys(0, sim.batch_size))
        torch.testing.assert_close(sim.state.vel, torch.zeros(1, 1, 2, dtype=F64))  # never moves
        if res.terminated.item():
            break
    assert k == expected
    assert res.event.item() == keys.EVENT_COLLISION and not res.truncated.item()
    assert res.reward.item() == pytest.approx(-20.0)
    # d_min is always the swept value of the step, whatever the check
    torch.testing.assert_close(res.d_min, t([1.4 - 0.25 * k]))


def test_pre_step_discomfort_uses_pre_step_distance() -> None:
    # robot from (0, 0) to (0.25, 0), static human at (0.95, 0): pre-step 0.35, swept 0.1
    sim = make_sim(collision_check="pre_step", num_humans=0, num_static=1)
    place(sim, [0.0, 0.0], [0.0, 10.0], [[0.95, 0.0]], [[0.95, 0.0]], [True])
    res = sim.step(t([[1.0, 0.0]]), first_keys(0, sim.batch_size))
    torch.testing.assert_close(res.d_min, t([0.1]))
    # no discomfort (0.35 >= 0.25): progress 2 * (10 - sqrt(10^2 + 0.25^2))
    assert res.reward.item() == pytest.approx(2 * (10.0 - math.hypot(10.0, 0.25)))
    sim = make_sim(num_humans=0, num_static=1)  # swept: discomfort (0.1 - 0.25) * 10 * 0.25
    place(sim, [0.0, 0.0], [0.0, 10.0], [[0.95, 0.0]], [[0.95, 0.0]], [True])
    assert sim.step(t([[1.0, 0.0]]), first_keys(0, sim.batch_size)).reward.item() == pytest.approx((0.1 - 0.25) * 10 * 0.25)


# --- success, timeout ----------------------------------------------------------------------------
@pytest.mark.parametrize("reward", ["navistar", "crowdnav"])
def test_reaching_goal_succeeds_and_terminates(reward: str) -> None:
    sim = make_sim(num_humans=0, num_static=1, reward=reward_preset(reward))
    place(sim, [0.0, 0.0], [0.4, 0.0], [[50.0, 50.0]], [[50.0, 50.0]], [True])
    res = sim.step(t([[1.0, 0.0]]), first_keys(0, sim.batch_size))  # ends at 0.25: 0.15 m from the goal < radius 0.3
    assert res.terminated.item() and not res.truncated.item()
    assert res.event.item() == keys.EVENT_SUCCESS
    assert res.reward.item() == pytest.approx(10.0 if reward == "navistar" else 1.0)


def test_timeout_only_without_terminal_event() -> None:
    sim = make_sim(batch=2, num_humans=0, num_static=1, time_limit=1.0)  # 4 steps
    place(sim, [0.0, 0.0], [10.0, 0.0], [[50.0, 0.0]], [[50.0, 0.0]], [True])
    sim.state.pos[1] = t([[1.45, 0.0]])  # env 1 hits the obstacle on step 4 (swept 0.85 - 1.0 < 0)
    for _ in range(3):
        res = sim.step(t([[1.0, 0.0], [1.0, 0.0]]), first_keys(0, sim.batch_size))
        assert not (res.terminated | res.truncated).any()
    res = sim.step(t([[1.0, 0.0], [1.0, 0.0]]), first_keys(0, sim.batch_size))
    assert res.truncated.tolist() == [True, False] and res.terminated.tolist() == [False, True]
    assert res.event.tolist() == [keys.EVENT_TIMEOUT, keys.EVENT_COLLISION]
    assert res.reward[0].item() == pytest.approx(2 * 0.25)  # the timeout step keeps its progress term


# --- rewards -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["navistar", "crowdnav"])
def test_reward_branches_hand_computed(name: str) -> None:
    cfg, dt = reward_preset(name), 0.25
    # rows: collision (also "success"), success (also discomfort), discomfort, progress, progress
    collided = torch.tensor([True, False, False, False, False])
    success = torch.tensor([True, True, False, False, False])
    d_min = t([-0.1, 0.05, 0.1, 0.3, float("inf")])
    prev, dist = t([5.0, 0.5, 4.0, 4.0, 3.0]), t([4.9, 0.2, 3.8, 3.8, 3.25])
    r = compute_reward(cfg, collided=collided, success=success, d_min=d_min, prev_dist=prev, dist=dist, dt=dt)
    if name == "navistar":
        expected = [-20.0, 10.0, (0.1 - 0.25) * 10.0 * 0.25, 2.0 * 0.2, 2.0 * -0.25]
    else:  # no progress term
        expected = [-0.25, 1.0, (0.1 - 0.2) * 0.5 * 0.25, 0.0, 0.0]
    torch.testing.assert_close(r, t(expected))


@pytest.mark.parametrize("name", ["navistar", "crowdnav"])
def test_reward_presets_match_hydra_yaml(name: str) -> None:
    path = REPO / "conf" / "reward" / f"{name}.yaml"
    assert RewardConfig(**OmegaConf.to_container(OmegaConf.load(path))) == reward_preset(name)
    with pytest.raises(ValueError, match="env.reward.name"):
        reward_preset("bogus")


# --- human motion --------------------------------------------------------------------------------
@pytest.mark.parametrize("policy", ["orca", "sf"])
def test_robot_visibility_changes_human_motion_only_when_visible(policy: str) -> None:
    def human_vel(visible: bool, robot_x: float) -> torch.Tensor:
        sim = make_sim(human_policy=policy, num_humans=1, robot=RobotConfig(visible=visible))
        place(sim, [robot_x, 0.0], [robot_x, 5.0], [[0.0, 0.0]], [[5.0, 0.0]], [False])
        sim.step(t([[0.0, 0.0]]), first_keys(0, sim.batch_size))
        return sim.state.vel[0, 0]

    alone = human_vel(False, 100.0)
    torch.testing.assert_close(human_vel(False, 0.9), alone)  # invisible robot in the way: ignored
    torch.testing.assert_close(human_vel(True, 100.0), alone)  # visible but far: same
    assert (human_vel(True, 0.9) - alone).abs().max() > 1e-3  # visible and in the way: avoided


def test_orca_preferred_velocity_and_static_agents() -> None:
    sim = make_sim(num_humans=2, num_static=1, goal_change_interval=0.0, end_goal_change_prob=0.0)
    # far apart: ORCA returns the preferred velocity d/|d| if |d| > 1 else d
    place(sim, [0.0, -40.0], [0.0, 40.0], [[0.0, 0.0], [30.0, 0.0], [-30.0, 0.0]],
          [[3.0, 4.0], [30.4, 0.3], [-20.0, 0.0]], [False, False, True])
    sim.step(t([[0.0, 0.0]]), first_keys(0, sim.batch_size))
    torch.testing.assert_close(sim.state.vel, t([[[0.6, 0.8], [0.4, 0.3], [0.0, 0.0]]]))
    torch.testing.assert_close(sim.state.pos[0, 2], t([-30.0, 0.0]))


def test_goal_redraw_on_arrival_and_periodic() -> None:
    sim = make_sim(num_humans=2, goal_change_interval=0.0, end_goal_change_prob=1.0)
    place(sim, [0.0, -40.0], [0.0, 40.0], [[0.0, 0.0], [5.0, 0.0]], [[0.1, 0.0], [5.0, 6.0]], [False, False])
    sim.step(t([[0.0, 0.0]]), first_keys(1, 1))
    goal = sim.state.goal[0]
    assert not torch.allclose(goal[0], t([0.1, 0.0]))  # arrived -> new goal
    assert goal[0].norm().item() == pytest.approx(9.0, abs=0.75)  # a circle-crossing point
    torch.testing.assert_close(goal[1], t([5.0, 6.0]))  # not arrived -> unchanged
    # periodic: every 0.5 s with probability 1, the timer restarts at each change
    sim = make_sim(num_humans=2, goal_change_interval=0.5, goal_change_prob=1.0, end_goal_change_prob=0.0)
    place(sim, [0.0, -40.0], [0.0, 40.0], [[0.0, 0.0], [5.0, 0.0]], [[0.0, 6.0], [5.0, 6.0]], [False, False])
    key = first_keys(2, 1)
    sim.step(t([[0.0, 0.0]]), key)
    torch.testing.assert_close(sim.state.goal[0], t([[0.0, 6.0], [5.0, 6.0]]))
    assert sim.state.goal_timer.item() == pytest.approx(0.25)
    sim.step(t([[0.0, 0.0]]), key)
    assert not torch.isclose(sim.state.goal[0], t([[0.0, 6.0], [5.0, 6.0]])).all(-1).any()
    assert sim.state.goal_timer.item() == 0.0


# --- reset, dtype --------------------------------------------------------------------------------
def test_partial_reset_writes_only_masked_envs() -> None:
    sim = make_sim(dtype=torch.float32, batch=6)
    key = first_keys(3, 6)
    sim.reset(key)
    for _ in range(3):
        sim.step(torch.zeros(6, 2), key)
    before = sim.state.clone()
    mask = torch.tensor([False, True, False, False, True, False])
    sim.reset(first_keys(3, 6, episode=1)[mask], mask)
    for name, old in before.tensors().items():
        new = getattr(sim.state, name)
        assert torch.equal(new[~mask], old[~mask]), name
    assert (sim.state.step_count[mask] == 0).all() and (sim.state.step_count[~mask] == 3).all()
    assert not torch.equal(sim.state.pos[mask], before.pos[mask])
    state = sim.state
    sim.reset(key[:0], torch.zeros(6, 1, dtype=torch.bool))  # nothing flagged: nothing drawn or changed
    assert sim.state is state
    with pytest.raises(ValueError, match=r"key has shape \(6,\), expected \(2,\): one episode key per env to reset"):
        sim.reset(key, mask)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_propagates_through_reset_and_step(dtype: torch.dtype) -> None:
    sim = make_sim(dtype=dtype, batch=3)
    key = first_keys(0, 3)
    sim.reset(key)
    res = sim.step(torch.ones(3, 2, dtype=torch.float32), key)
    for name, x in sim.state.tensors().items():
        if x.is_floating_point():
            assert x.dtype == dtype, name
    assert res.reward.dtype == dtype and res.d_min.dtype == dtype and res.event.dtype == torch.long
