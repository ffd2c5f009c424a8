"""Non-learned robot policies: hand-computed cases, equality with the ORCA core, env behaviour, configs."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import hydra
import pytest
import torch
from tensordict import TensorDict

from navidiff import keys
from navidiff.envs import make_env, make_env_config
from navidiff.eval.rollout import rollout_events
from navidiff.policies import (
    make_orca_policy,
    make_policy,
    make_social_force_policy,
    make_straight_line_policy,
    orca_robot_inputs,
)
from navidiff.sim.orca import orca_step

POLICY_DIR = Path(__file__).resolve().parents[1] / "conf" / "policy"
POLICY_NAMES = sorted(p.stem for p in POLICY_DIR.glob("*.yaml"))
DT = 0.25


def _obs(robot: list, agents: list, mask: list, static: list) -> TensorDict:
    """Observation TensorDict from nested lists (float64 for exact comparisons)."""
    b = len(robot)
    return TensorDict(
        {
            keys.ROBOT_STATE: torch.tensor(robot, dtype=torch.float64),
            keys.AGENTS: torch.tensor(agents, dtype=torch.float64).reshape(b, -1, 5),
            keys.AGENT_MASK: torch.tensor(mask, dtype=torch.bool).reshape(b, -1),
            keys.AGENT_IS_STATIC: torch.tensor(static, dtype=torch.bool).reshape(b, -1),
        },
        batch_size=[b],
    )


def _observe(env) -> TensorDict:
    """The env's observation of its current (possibly hand-written) sim state."""
    s = env.sim.state
    scalars = (s.robot_radius[:, None], s.robot_goal, s.robot_v_pref[:, None], s.robot_theta[:, None])
    parts = (s.robot_pos, s.robot_vel, *scalars)
    robot = torch.cat(parts, -1)
    agents = torch.where(s.mask[..., None], torch.cat((s.pos, s.vel, s.radius[..., None]), -1), 0.0)
    return TensorDict(
        {
            keys.ROBOT_STATE: robot,
            keys.AGENTS: agents,
            keys.AGENT_MASK: s.mask.clone(),
            keys.AGENT_IS_STATIC: s.is_static.clone(),
        },
        batch_size=env.batch_size,
    )


# --- ORCA robot ----------------------------------------------------------------------------------
def test_orca_no_humans_heads_to_goal_at_v_pref_and_slows_in_last_metre() -> None:
    far = [0, 0, 0, 0, 0.3, 5, 0, 1.0, 0]
    slow = [1, 1, 0, 0, 0.3, 1, -3, 0.5, 0]
    near = [0, 0, 0, 0, 0.3, 0.3, 0.4, 1.0, 0]
    zero = [[0.0] * 5] * 2
    td = _obs([far, slow, near], [zero] * 3, [[False, False]] * 3, [[False, False]] * 3)
    action = make_orca_policy(time_step=DT)(td)[keys.ACTION]
    torch.testing.assert_close(action[0], torch.tensor([1.0, 0.0], dtype=torch.float64))  # v_pref 1 along d
    torch.testing.assert_close(action[1], torch.tensor([0.0, -0.5], dtype=torch.float64))  # capped at v_pref 0.5
    torch.testing.assert_close(action[2], torch.tensor([0.3, 0.4], dtype=torch.float64))  # |d| = 0.5 < 1: pref = d
    # No agent slots at all (N = 0) takes the same path.
    td0 = _obs([far], [[]], [[]], [[]])
    torch.testing.assert_close(make_orca_policy(time_step=DT)(td0)[keys.ACTION][0], action[0])


def test_orca_action_is_row_zero_of_orca_step() -> None:
    robot = [[0.0, 0.0, 0.3, 0.8, 0.3, 1.0, 6.0, 1.0, 0.0], [2.0, -1.0, 0.0, 0.0, 0.4, -3.0, -1.0, 0.8, 1.0]]
    agents = [
        [[0.2, 1.5, 0.0, -1.0, 0.3], [1.0, 1.0, 0.0, 0.0, 0.5], [-0.7, 0.9, 0.5, 0.0, 0.3], [0, 0, 0, 0, 0]],
        [[0.5, -1.2, 0.7, 0.1, 0.35], [0.9, -0.6, 0.0, 0.0, 0.3], [9.0, 9.0, -1.0, -1.0, 0.3], [0, 0, 0, 0, 0]],
    ]
    mask = [[True, True, True, False], [True, True, True, False]]
    static = [[False, True, False, False], [False, True, False, False]]
    td = _obs(robot, agents, mask, static)
    params = dict(neighbor_dist=10.0, max_neighbors=-1, time_horizon=5.0)
    action = make_orca_policy(time_step=DT, safety_space=0.1, **params)(td)[keys.ACTION]

    r, a = torch.tensor(robot, dtype=torch.float64), torch.tensor(agents, dtype=torch.float64)
    pos = torch.cat((r[:, None, :2], a[..., :2]), 1)
    vel = torch.cat((r[:, None, 2:4], a[..., 2:4]), 1)
    d = r[:, 5:7] - r[:, :2]
    pref = torch.zeros_like(pos)
    pref[:, 0] = torch.where(d.norm(dim=-1, keepdim=True) > 1, d / d.norm(dim=-1, keepdim=True), d)
    radius = torch.cat((r[:, 4:5], a[..., 4]), 1) + 0.01 + 0.1
    max_speed = torch.cat((r[:, 7:8], torch.tensor([[1.0, 0.0, 1.0, 0.0]] * 2, dtype=torch.float64)), 1)
    full_mask = torch.tensor([[True] + m for m in mask])
    direct = orca_step(pos, vel, pref, radius, max_speed, full_mask, dt=DT, **params)
    torch.testing.assert_close(action, direct[:, 0], rtol=0, atol=1e-12)
    assert not torch.allclose(action, pref[:, 0])  # the neighbours matter here
    scene = orca_robot_inputs(td[keys.ROBOT_STATE], td[keys.AGENTS], td[keys.AGENT_MASK], td[keys.AGENT_IS_STATIC])
    assert torch.all(scene["max_speed"][:, 2] == 0) and torch.all(scene["velocities"][:, 2] == 0)  # static rows


def _static_obstacle_env():
    overrides = ["env=tiny", "env.num_humans=0", "env.num_static=1", "env.time_limit=20", "env.circle_radius=4"]
    cfg = make_env_config(overrides)
    env = make_env(cfg, transforms=False, batch_size=1, seed=0)
    env.reset()
    s, f = env.sim.state, dict(dtype=env.sim.state.pos.dtype)
    # The obstacle sits 5 cm off the straight path: a perfectly symmetric head-on case is an ORCA
    # deadlock (the robot stops in front of it), as in RVO2 without its random perturbation.
    obstacle = torch.tensor([[[0.05, 0.0]]], **f)
    env.sim.state = dataclasses.replace(
        s,
        robot_pos=torch.tensor([[0.0, -3.0]], **f),
        robot_goal=torch.tensor([[0.0, 3.0]], **f),
        robot_vel=torch.zeros(1, 2, **f),
        pos=obstacle,
        goal=obstacle.clone(),
        vel=torch.zeros(1, 1, 2, **f),
    )
    assert bool(env.sim.state.is_static.all())
    return cfg, env


@pytest.mark.parametrize("name", ["orca", "linear"])
def test_static_obstacle_on_path(name: str) -> None:
    cfg, env = _static_obstacle_env()
    policy = make_policy({"name": name}, cfg)
    td = _observe(env)
    xs, d_min, event = [], [], keys.EVENT_RUNNING
    for _ in range(80):  # time_limit 20 s
        td = env.step(policy(td))[keys.NEXT]
        xs.append(float(td[keys.ROBOT_STATE][0, 0]))
        d_min.append(float(td[keys.D_MIN][0]))
        event = int(td[keys.EVENT][0])
        if bool(td[keys.DONE][0]):
            break
    if name == "linear":  # the reference: straight through the obstacle
        assert event == keys.EVENT_COLLISION and max(abs(x) for x in xs) < 1e-6
        return
    assert abs(xs[2]) > 0.01  # deviates early, to the side away from the obstacle's offset
    assert min(xs) < -0.3  # passes beside it with real clearance
    assert event == keys.EVENT_SUCCESS and min(d_min) > 0


def test_orca_collides_less_than_straight_line_on_tiny_visible() -> None:
    cfg = make_env_config(["env=tiny", "env.robot.visible=true", "batch_size=64", "seed=0"])
    counts = {}
    for name in ("linear", "orca"):
        env = make_env(cfg, transforms=False)  # same seed: the same 64 scenes for both
        record = rollout_events(env, make_policy({"name": name}, cfg))
        counts[name] = int((record["event"] == keys.EVENT_COLLISION).sum())
    assert counts["orca"] < counts["linear"], counts
    assert counts["linear"] >= 10  # the comparison is not vacuous


# --- social-force robot --------------------------------------------------------------------------
def test_social_force_one_neighbour_hand_computed() -> None:
    # Robot at rest at the origin, goal along +x, one human 1 m above it (both r = 0.3).
    robot = [[0.0, 0.0, 0.0, 0.0, 0.3, 5.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.3, 5.0, 0.0, 1.0, 0.0]]
    agents = [[[0.0, 1.0, 0.5, 0.0, 0.3]], [[0.0, 1.0, 0.5, 0.0, 0.3]]]
    td = _obs(robot, agents, [[True], [False]], [[False], [False]])
    action = make_social_force_policy(time_step=DT, A=2.0, B=1.0, KI=1.0)(td)[keys.ACTION]
    goal_only = torch.tensor([1.0 * DT, 0.0], dtype=torch.float64)  # KI (v_pref e - v) dt
    torch.testing.assert_close(action[1], goal_only)  # masked neighbour: no force
    alone = _obs(robot[:1], [[]], [[]], [[]])  # no agent slots at all
    torch.testing.assert_close(make_social_force_policy(time_step=DT)(alone)[keys.ACTION][0], goal_only)
    push = action[0] - goal_only
    magnitude = 2.0 * math.exp((0.3 + 0.3 - 1.0) / 1.0) * DT  # A exp((r + r_j - d) / B) dt
    torch.testing.assert_close(push, torch.tensor([0.0, -magnitude], dtype=torch.float64))  # away from it
    # Close and moving fast: the result is norm-clipped to v_pref.
    td[keys.AGENTS][0, 0, :2] = torch.tensor([0.0, 0.65], dtype=torch.float64)
    td[keys.ROBOT_STATE][0, 2:4] = torch.tensor([0.9, 0.0], dtype=torch.float64)
    fast = make_social_force_policy(time_step=DT)(td)[keys.ACTION][0]
    a = torch.tensor([1.0 - 0.9, -2.0 * math.exp(0.6 - 0.65)], dtype=torch.float64)
    raw = torch.tensor([0.9, 0.0], dtype=torch.float64) + a * DT
    torch.testing.assert_close(fast, raw / raw.norm())


# --- configs -------------------------------------------------------------------------------------
def test_policy_files_exist() -> None:
    assert POLICY_NAMES == ["linear", "orca", "social_force"]


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_every_policy_config_instantiates_and_acts_inside_spec(name: str) -> None:
    cfg = make_env_config(["env=tiny", f"policy={name}", "batch_size=8", "seed=3"])
    policy = hydra.utils.instantiate(cfg.policy, env_cfg=cfg.env)
    by_name = make_policy(cfg.policy, cfg)
    env = make_env(cfg, transforms=False)
    td = env.reset()
    for _ in range(5):
        td = policy(td)
        assert env.action_spec.is_in(td[keys.ACTION]), td[keys.ACTION]
        assert torch.equal(td[keys.ACTION], by_name(td.clone())[keys.ACTION])
        td = env.step(td)[keys.NEXT]


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_every_policy_yaml_field_is_commented(name: str) -> None:
    for line in (POLICY_DIR / f"{name}.yaml").read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            assert "#" in line, f"{name}.yaml: field without a comment: {line!r}"


def test_time_step_comes_from_env() -> None:
    cfg = make_env_config(["env=tiny", "env.time_step=0.1"])
    for name in POLICY_NAMES:
        policy = make_policy({"name": name}, cfg)
        params = getattr(policy.module, "params", None)
        if params is not None:
            assert params["time_step"] == 0.1
    near = _obs([[0, 0, 0, 0, 0.3, 0.05, 0, 1.0, 0]], [[]], [[]], [[]])  # 5 cm: linear slows to d / dt
    torch.testing.assert_close(make_policy({"name": "linear"}, cfg)(near)[keys.ACTION][0, 0].item(), 0.5)


def test_policy_errors_name_the_field() -> None:
    cfg = make_env_config(["env=tiny"])
    with pytest.raises(ValueError, match="policy.name='rrt'"):
        make_policy({"name": "rrt"}, cfg)
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['tau'\]"):
        make_policy({"name": "orca", "tau": 2.0}, cfg)
    with pytest.raises(ValueError, match="time_step"):
        make_orca_policy()
    with pytest.raises(ValueError, match="max_neighbors"):
        make_orca_policy(time_step=DT, max_neighbors=-3)
    unicycle = make_env_config(["env=tiny", "env.robot.kinematics=unicycle"])
    for builder in (make_orca_policy, make_social_force_policy, make_straight_line_policy):
        with pytest.raises(ValueError, match="env.robot.kinematics='unicycle'"):
            builder(unicycle)


def test_orca_and_social_force_robots_take_the_preference_when_asked():
    """use_preference: ORCA's margin follows the social distance (each radius + max(d/2, safety_space)) and
    its max speed the speed fraction; social force's desired speed is fraction * v_pref; without the
    option the preference is not an input at all."""
    # two envs, a robot alone (v_pref 1, heading to a far goal) and one with a human 1.5 m ahead
    obs = _obs([[0, 0, 0, 0, 0.3, 10, 0, 1.0, 0]] * 2, [[[50, 50, 0, 0, 0.3]], [[1.5, 0, 0, 0, 0.3]]],
               [[True], [True]], [[False], [False]])
    obs[keys.PREFERENCE] = torch.tensor([[0.6, 0.0, 0.5], [0.2, 1.0, 1.0]], dtype=torch.float64)
    scene = orca_robot_inputs(obs[keys.ROBOT_STATE], obs[keys.AGENTS], obs[keys.AGENT_MASK],
                              obs[keys.AGENT_IS_STATIC], safety_space=0.25, radius_inflation=0.01,
                              social_distance=obs[keys.PREFERENCE][:, 0], speed_fraction=obs[keys.PREFERENCE][:, 2])
    torch.testing.assert_close(scene["radius"], torch.tensor([[0.61, 0.61], [0.56, 0.56]], dtype=torch.float64))
    torch.testing.assert_close(scene["max_speed"][:, 0], torch.tensor([0.5, 1.0], dtype=torch.float64))
    orca = make_orca_policy(time_step=DT, use_preference=True)
    assert keys.PREFERENCE in orca.in_keys and keys.PREFERENCE not in make_orca_policy(time_step=DT).in_keys
    action = orca(obs.clone())[keys.ACTION]
    torch.testing.assert_close(action[0], torch.tensor([0.5, 0.0], dtype=torch.float64))  # alone: the capped speed
    near = obs.clone()
    near[keys.PREFERENCE][1, 0] = 0.6
    assert (orca(near)[keys.ACTION][1] - action[1]).abs().max() > 1e-3  # a wider margin changes the avoidance
    sf = make_social_force_policy(time_step=DT, use_preference=True)
    assert keys.PREFERENCE in sf.in_keys and keys.PREFERENCE not in make_social_force_policy(time_step=DT).in_keys
    td = obs[:1].clone()
    speeds = []
    for _ in range(60):  # v' = v + KI (fraction v_pref e - v) dt: relaxes to 0.5 m/s and never beyond
        v = sf(td.clone())[keys.ACTION]
        speeds.append(float(v.norm()))
        td[keys.ROBOT_STATE][:, 2:4] = v
    assert max(speeds) <= 0.5 + 1e-12 and abs(speeds[-1] - 0.5) < 1e-3
    with pytest.raises(ValueError, match="policy.use_preference='yes': must be true or false"):
        make_orca_policy(time_step=DT, use_preference="yes")
