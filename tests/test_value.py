"""algo=value (CrowdNav's value learning): lookahead against hand computations, the 81 actions and their frame,
targets, memory, imitation, one V-learning iteration, the greedy policy, start-up errors, resume (docs/baselines.md)."""
from __future__ import annotations

import math
import re

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from navidiff import keys
from navidiff.envs.factory import make_env, make_env_config, to_env_config
from navidiff.envs.transforms import robot_centric
from navidiff.eval.evaluate import evaluate_setting, load_policy
from navidiff.models.lookahead import (
    action_set, candidate_commands, lookahead_reward, lookahead_values, propagate, speed_fractions,
)
from navidiff.models.value import LookaheadPolicy, ValuePolicy, make_value_network
from navidiff.objectives.value import (
    OBS_KEYS, ValueMemory, epsilon_at, epsilon_greedy, fit_epochs, make_value_optimizer,
    mc_returns, td_targets, value_loss,
)
from navidiff.sim.rewards import reward_preset
from navidiff.train import demonstrations as demos
from navidiff.train.checkpoint import checkpoint_digest, load_checkpoint
from navidiff.train.pipeline import run_training
from navidiff.train.value import EpisodeBuffer, make_value_learner, training_config

torch.set_num_threads(1)
DT, GAMMA_BAR = 0.25, 0.9 ** 0.25  # gamma^(dt v_pref) with v_pref 1
CROWDNAV = reward_preset("crowdnav")
TINY = ["experiment=sarl_value", "env=tiny", "env.num_humans=3", "threads=1", "algo.num_envs=4", "algo.il_episodes=0",
        "algo.train_episodes=4", "algo.train_batches=5", "algo.batch_size=8", "algo.val_episodes=2",
        "train.eval_every=0", "train.final_eval=false", "train.progress=false", "logger=none"]


def _scene():
    """Robot at the origin heading +x, goal (0, 4) (straight up); humans at (0.75, 0) moving (-0.5, 0) and
    (-2, 1) moving (0, 0.4), radius 0.3; a third, padded slot (garbage values, mask False)."""
    robot = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, 0.0]])
    agents = torch.tensor([[[0.75, 0.0, -0.5, 0.0, 0.3], [-2.0, 1.0, 0.0, 0.4, 0.3], [0.1, 0.1, 5.0, 5.0, 9.0]]])
    mask = torch.tensor([[True, True, False]])
    return robot, agents, mask, torch.zeros_like(mask)


def test_propagate_and_reward_match_a_hand_computation() -> None:
    robot, agents, mask, _ = _scene()
    commands = torch.tensor([[[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [3.0, 4.0]]])  # last one is norm-clipped to 1
    prop = propagate(robot, agents, mask, commands, dt=DT, kinematics="holonomic", max_angular_speed=math.pi)
    want_robot = torch.tensor([[0.25, 0.0, 1.0, 0.0], [-0.25, 0.0, -1.0, 0.0], [0.0, 0.25, 0.0, 1.0],
                               [0.15, 0.2, 0.6, 0.8]])
    torch.testing.assert_close(prop.robot_state[0, :, :4], want_robot)
    heading = torch.tensor([0.0, math.pi, math.pi / 2, math.atan2(0.8, 0.6)])  # along the velocity
    torch.testing.assert_close(prop.robot_state[0, :, 8], heading)
    torch.testing.assert_close(prop.robot_state[0, :, 4:8], robot[:, 4:8].expand(4, 4))  # radius, goal, v_pref kept
    humans = torch.tensor([[0.625, 0.0, -0.5, 0.0, 0.3], [-2.0, 1.1, 0.0, 0.4, 0.3], [0.0] * 5])
    for a in range(4):  # humans at constant velocity, the same for every candidate; the padded row 0
        torch.testing.assert_close(prop.agents[0, a], humans)
    reward, d_min, collided, success = lookahead_reward(CROWDNAV, robot, agents, mask, prop, DT)
    # (1, 0): closing at 1.5 m/s, gap 0.75 - 1.5 * 0.25 = 0.375 < 0.6 -> collision
    # (-1, 0): opening, the closest is the start: 0.75 - 0.6 = 0.15 < 0.2 -> discomfort (0.15 - 0.2) * 0.5 * dt
    # (0, 1): relative d = (0.75, 0), w = (-0.5, -1): t* = 0.3 -> clamped to 0.25, closest (0.625, -0.25)
    # (0.6, 0.8): w = (-1.1, -0.8): t* = 0.825 / 1.85 -> 0.25, closest (0.475, -0.2): a collision within the step
    d_up, d_diag = math.hypot(0.625, -0.25) - 0.6, math.hypot(0.475, -0.2) - 0.6
    torch.testing.assert_close(d_min[0], torch.tensor([0.375 - 0.6, 0.15, d_up, d_diag]))
    assert collided[0].tolist() == [True, False, False, True] and not success.any()
    torch.testing.assert_close(reward[0, :3], torch.tensor([-0.25, (0.15 - 0.2) * 0.5 * DT, (d_up - 0.2) * 0.5 * DT]))


def test_lookahead_values_run_one_forward_over_all_candidates() -> None:
    """value = R + gamma^(dt v_pref) V(s'), V here the (negative) distance to goal of the propagated state."""
    robot, agents, mask, static = _scene()
    robot = torch.cat([robot, robot + torch.tensor([0.0, -2.0, 0, 0, 0, 0, 0, 0, 0])])  # a second env, far away
    agents, mask, static = agents.expand(2, -1, -1), mask.expand(2, -1), static.expand(2, -1)
    calls = []

    def value_fn(robot_rc, agents_rc, m, s):
        calls.append(robot_rc.shape[0])
        assert agents_rc.shape == (robot_rc.shape[0], 3, 7) and not m[:, 2].any()
        return -robot_rc[:, 0:1]

    commands = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]).expand(2, 3, 2)
    values = lookahead_values(value_fn, robot, agents, mask, static, commands, dt=DT, gamma=0.9,
                              kinematics="holonomic", max_angular_speed=math.pi, reward_cfg=CROWDNAV,
                              use_heading=False)
    assert calls == [6]  # B x A states in one call
    d_up = math.hypot(0.625, -0.25) - 0.6
    want0 = [-0.25 - GAMMA_BAR * math.hypot(0.25, 4.0), (d_up - 0.2) * 0.5 * DT - GAMMA_BAR * 3.75,
             (0.625 - 0.6 - 0.2) * 0.5 * DT - GAMMA_BAR * 4.0]  # standing: the human comes to 0.625 m
    torch.testing.assert_close(values[0], torch.tensor(want0))
    # env 2 at (0, -2): human 1 is 2.1 m away, nothing in reach: the reward is 0
    torch.testing.assert_close(values[1], -GAMMA_BAR * torch.tensor([math.hypot(0.25, 6.0), 5.75, 6.0]))
    masked = lookahead_values(value_fn, robot, agents, mask, static, commands, dt=DT, gamma=0.9,
                              kinematics="holonomic", max_angular_speed=math.pi, reward_cfg=CROWDNAV,
                              use_heading=False, bootstrap_terminal=False)
    assert masked[0, 0] == -0.25 and torch.equal(masked[0, 1:], values[0, 1:])


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_action_sets_are_crowdnavs(kinematics: str) -> None:
    v_pref = torch.tensor([1.0, 2.0])
    actions = action_set(kinematics, v_pref, DT)
    assert actions.shape == (2, 81, 2) and torch.equal(actions[:, 0], torch.zeros(2, 2))  # the stop action
    speeds = torch.tensor([(math.exp((i + 1) / 5) - 1) / (math.e - 1) for i in range(5)])
    torch.testing.assert_close(speed_fractions(), speeds)
    assert speeds[-1] == pytest.approx(1.0)
    moves = actions[:, 1:].reshape(2, 16, 5, 2)  # rotation-major: 16 headings x 5 speeds
    if kinematics == "holonomic":
        torch.testing.assert_close(torch.linalg.vector_norm(moves, dim=-1), v_pref.view(2, 1, 1) * speeds.expand(16, 5))
        heading = torch.atan2(moves[..., 1], moves[..., 0])
        want = torch.remainder(torch.arange(16) * 2 * math.pi / 16 + math.pi, 2 * math.pi) - math.pi
        torch.testing.assert_close(torch.remainder(heading[0] - want.view(16, 1) + math.pi, 2 * math.pi) - math.pi,
                                   torch.zeros(16, 5), atol=1e-6, rtol=0)
    else:
        torch.testing.assert_close(moves[..., 0], v_pref.view(2, 1, 1) * speeds.expand(16, 5))
        rot = torch.linspace(-math.pi / 4, math.pi / 4, 16)
        torch.testing.assert_close(moves[..., 1] * DT, rot.view(1, 16, 1).expand(2, 16, 5))
    assert torch.unique(actions[0], dim=0).shape[0] == 81


@pytest.mark.parametrize("frame", ["robot", "world"])
def test_action_frame_and_the_env_agree_with_propagate(frame: str) -> None:
    """Holonomic heading 0 is the goal direction in the robot frame and world +x in the world frame; the robot
    state after one real env step equals the propagated one (holonomic and unicycle)."""
    for kin in ("holonomic", "unicycle"):
        cfg = make_env_config(["env=tiny", f"env.robot.kinematics={kin}"])
        env = make_env(cfg, batch_size=3, seed=5, transforms=False)
        td = env.reset()
        robot = td[keys.ROBOT_STATE]
        commands = candidate_commands(action_set(kin, robot[:, 7], DT), robot, kin, frame, math.pi)
        fastest = commands[:, 5]  # heading / rotation index 0 at full speed
        if kin == "holonomic":
            to_goal = robot[:, 5:7] - robot[:, 0:2]
            want = to_goal / to_goal.norm(dim=-1, keepdim=True) if frame == "robot" else torch.tensor([[1.0, 0.0]] * 3)
            torch.testing.assert_close(fastest, want)
        index = torch.tensor([5, 37, 80])
        pick = commands[torch.arange(3), index]
        prop = propagate(robot, td[keys.AGENTS], td[keys.AGENT_MASK], commands, dt=DT, kinematics=kin,
                         max_angular_speed=math.pi)
        td[keys.ACTION] = pick
        nxt = env.step(td)[keys.NEXT]
        torch.testing.assert_close(nxt[keys.ROBOT_STATE], prop.robot_state[torch.arange(3), index])


def test_targets_schedules_and_memory_by_hand() -> None:
    reward = torch.tensor([[0.0, -0.1, 1.0, 0.0]])
    alive = torch.tensor([[True, True, True, False]])
    g = 0.8
    torch.testing.assert_close(mc_returns(reward, alive, torch.tensor([g])),
                               torch.tensor([[-0.1 * g + g * g, -0.1 + g, 1.0, 0.0]]))
    y = td_targets(torch.tensor([0.5, 1.0]), torch.tensor([False, True]), torch.tensor([g, g]),
                   torch.tensor([2.0, 9.0]))
    torch.testing.assert_close(y, torch.tensor([0.5 + g * 2.0, 1.0]))
    assert [epsilon_at(e, 0.5, 0.1, 4000) for e in (0, 2000, 4000, 9000)] == pytest.approx([0.5, 0.3, 0.1, 0.1])
    values = torch.tensor([[0.0, 3.0, 1.0]] * 400)
    pick = epsilon_greedy(values, 0.3, torch.Generator().manual_seed(0))
    assert 0.7 < float((pick == 1).float().mean()) < 0.85  # 0.7 greedy + 0.3 / 3 random hits
    assert torch.equal(epsilon_greedy(values, 0.0, torch.Generator()), torch.ones(400, dtype=torch.long))
    mem = ValueMemory(5)

    def rows(a: int, b: int) -> TensorDict:
        return TensorDict({keys.VALUE_TARGET: torch.arange(a, b, dtype=torch.float32).unsqueeze(-1)}, [b - a])

    mem.extend(rows(0, 3))
    mem.extend(rows(3, 7))  # wraps: 5 and 6 overwrite 0 and 1
    assert len(mem) == 5 and mem.contents()[keys.VALUE_TARGET].flatten().tolist() == [5, 6, 2, 3, 4]
    mem.extend(rows(10, 17))  # more than the capacity: the last 5 stay, the cursor moves on by 7
    assert sorted(mem.contents()[keys.VALUE_TARGET].flatten().tolist()) == [12, 13, 14, 15, 16]
    again = ValueMemory(1)
    again.load_state_dict(mem.state_dict())
    again.extend(rows(20, 21))
    mem.extend(rows(20, 21))
    assert torch.equal(again.contents()[keys.VALUE_TARGET], mem.contents()[keys.VALUE_TARGET])


def _demo_cfg(tmp_path, *extra: str):
    return make_env_config([*TINY, "algo.il_episodes=6", "algo.il_num_envs=4", "env.time_limit=10.0",
                            f"run_dir={tmp_path}", *extra])


def test_demonstrations_record_the_value_input_and_returns_and_are_cached(tmp_path, monkeypatch) -> None:
    cfg = _demo_cfg(tmp_path)
    data, stats = demos.load_or_make_demonstrations(cfg, tmp_path, 4)
    assert stats["episodes"] == 6 and stats["pairs"] == data.shape[0] > 0 and stats["timeout_rate"] < 1
    # the first pair of the first kept episode is the reset observation of its slot, in the robot-centric frame
    kept = [i for i in range(6) if _event(cfg, i) in (keys.EVENT_SUCCESS, keys.EVENT_COLLISION)]
    env = make_env(OmegaConf.to_container(cfg.env), batch_size=1, seed=0, transforms=False,
                   first_slot=demos.DEMO_SLOT_BASE + kept[0])
    td = env.reset()
    robot_rc, agents_rc = robot_centric(td[keys.ROBOT_STATE], td[keys.AGENTS], td[keys.AGENT_MASK], False)
    torch.testing.assert_close(data[keys.ROBOT_RC][0], robot_rc[0])
    torch.testing.assert_close(data[keys.AGENTS_RC][0], agents_rc[0])
    assert torch.isfinite(data[keys.VALUE_TARGET]).all() and data[keys.VALUE_TARGET].max() <= 1.0 + 1e-6  # success: +1
    monkeypatch.setattr(demos, "make_demonstrations", lambda *a: pytest.fail("the cached set was not reused"))
    again, _ = demos.load_or_make_demonstrations(cfg, tmp_path, 4)
    assert torch.equal(again[keys.VALUE_TARGET], data[keys.VALUE_TARGET])
    with pytest.raises(ValueError, match=r"other settings \(episodes differ\)"):
        demos.load_or_make_demonstrations(_demo_cfg(tmp_path, "algo.il_episodes=5"), tmp_path, 4)


def _event(cfg, i: int) -> int:
    """The event of demonstration episode i, replayed alone (episodes do not depend on the batch)."""
    demo = demos.demonstration_config(cfg)
    return int(demos._rollout(demo, i, 1, "cpu")[1][0])


@pytest.mark.parametrize("optimizer, lr", [("sgd", 0.01), ("adam", 0.001)])  # CrowdNav's; RGL's code's
def test_imitation_reduces_the_value_loss(tmp_path, optimizer: str, lr: float) -> None:
    cfg = _demo_cfg(tmp_path)
    cfg.algo.optimizer = optimizer
    data, _ = demos.load_or_make_demonstrations(cfg, tmp_path, 4)
    torch.manual_seed(0)
    net = make_value_network(cfg.model, to_env_config(cfg.env), [])
    mem = ValueMemory(1000)
    mem.extend(data)
    with torch.no_grad():
        before = float(value_loss(net, mem.contents()))
    optim = make_value_optimizer(cfg.algo, net.parameters(), lr)
    assert type(optim) is {"sgd": torch.optim.SGD, "adam": torch.optim.Adam}[optimizer]
    group = optim.param_groups[0]
    assert group["lr"] == lr and (group["momentum"] == 0.9 if optimizer == "sgd" else "momentum" not in group)
    losses = fit_epochs(net, optim, mem, 20, 16, torch.Generator().manual_seed(0))
    with torch.no_grad():
        after = float(value_loss(net, mem.contents()))
    assert len(losses) == 20 and after < 0.5 * before and losses[-1] < losses[0]


def test_episode_buffer_keeps_the_step_targets_or_gives_the_returns() -> None:
    """Env 0 ends after 3 steps, env 1 is not kept. rl_target=td: the targets written at step time come
    back; rl_target=mc (targets hold the rewards 0, -0.1, 1), discount 0.5 -> returns
    0 + 0.5 (-0.1 + 0.5 * 1) = 0.2, -0.1 + 0.5 = 0.4, 1 (hand-computed)."""
    like = TensorDict({keys.ROBOT_RC: torch.zeros(2, 1), keys.VALUE_TARGET: torch.zeros(2, 1)}, batch_size=[2])
    length, keep = torch.tensor([3, 3]), torch.tensor([True, False])
    out = {}
    for name, targets in (("td", (10.0, 11.0, 12.0)), ("mc", (0.0, -0.1, 1.0))):
        buf = EpisodeBuffer(like, 4)
        for t, y in enumerate(targets):
            rows = TensorDict({keys.ROBOT_RC: torch.tensor([[float(t)], [9.0]]),
                               keys.VALUE_TARGET: torch.tensor([[y], [5.0]])}, batch_size=[2])
            buf.write(torch.tensor([t, t]), rows)
        out[name] = buf.finish(length, keep, torch.tensor([0.5, 0.5]) if name == "mc" else None)
    assert out["td"][keys.VALUE_TARGET].flatten().tolist() == [10.0, 11.0, 12.0]
    assert out["mc"][keys.ROBOT_RC].flatten().tolist() == [0.0, 1.0, 2.0]
    torch.testing.assert_close(out["mc"][keys.VALUE_TARGET].flatten(), torch.tensor([0.2, 0.4, 1.0]))


@pytest.mark.parametrize("target", ["td", "mc"])
def test_one_value_learning_iteration_moves_every_parameter(tmp_path, target: str) -> None:
    cfg = make_env_config([*TINY, f"run_dir={tmp_path}", "algo.epsilon_start=1.0", "algo.num_envs=8",
                           "algo.train_episodes=8", f"algo.rl_target={target}"])
    learner = make_value_learner(cfg)
    before = {k: p.detach().clone() for k, p in learner.net.named_parameters()}
    target = {k: p.detach().clone() for k, p in learner.target.named_parameters()}
    state = {"iteration": 0, "frames": 0, "episodes": 0, "updates": 0}
    row = learner.iteration(state)
    assert state["episodes"] >= 8 and row["memory"] > 0 and row["updates"] == 5 * state["episodes"]
    assert math.isfinite(row["loss"]) and row["epsilon"] == 1.0
    unchanged = [k for k, p in learner.net.named_parameters() if torch.equal(p.detach(), before[k])]
    assert not unchanged, unchanged
    assert all(torch.isfinite(p).all() for p in learner.net.parameters())
    assert all(torch.equal(p, target[k]) for k, p in learner.target.named_parameters())  # < 50 episodes: no copy yet
    rows = learner.memory.contents()
    assert set(OBS_KEYS) <= set(rows.keys()) and torch.isfinite(rows[keys.VALUE_TARGET]).all()


def test_timeouts_are_stored_only_when_asked(tmp_path) -> None:
    """Same seed, same first iteration: store_timeouts adds exactly max_steps rows per timed-out episode."""
    stored = {}
    for flag in (False, True):
        cfg = make_env_config([*TINY, f"run_dir={tmp_path}", "algo.epsilon_start=1.0", "algo.num_envs=8",
                               "algo.train_episodes=8", "env.time_limit=2.0", f"algo.store_timeouts={flag}"])
        learner = make_value_learner(cfg)
        state = {"iteration": 0, "frames": 0, "episodes": 0, "updates": 0}
        row = learner.iteration(state)
        stored[flag] = row["stored"]
        timeouts = round(row["timeout_rate"] * state["episodes"])
    steps = int(round(2.0 / to_env_config(cfg.env).time_step))
    assert timeouts > 0 and stored[True] - stored[False] == steps * timeouts


def test_cadrl_min_pooling_is_the_minimum_of_the_pair_values() -> None:
    """CrowdNav's cadrl.py: V of a scene = min over its humans of V(robot, human_i); the padded slot and (here)
    the static obstacle take no part; one human: the nearest-human value; none: the no-human pair."""
    cfg = make_env_config(["experiment=cadrl_value", "env=tiny"])
    torch.manual_seed(0)
    net = make_value_network(cfg.model, to_env_config(cfg.env), [], "min").double()
    nearest = make_value_network(cfg.model, to_env_config(cfg.env), [], "nearest").double()
    nearest.load_state_dict(net.state_dict())
    robot, agents, mask, static = _scene()
    agents = torch.cat([agents, torch.tensor([[[0.5, -0.5, 0.0, 0.0, 0.3]]])], dim=1)  # a static obstacle, nearer
    mask, static = torch.cat([mask, torch.tensor([[True]])], 1), torch.tensor([[False, False, False, True]])
    robot_rc, agents_rc = robot_centric(robot, agents, mask, False)
    obs = [robot_rc.double(), agents_rc.double(), mask, static]
    alone = []
    for i in (0, 1):  # each human as the only agent
        only = torch.zeros_like(mask)
        only[0, i] = True
        alone.append(nearest(obs[0], obs[1], only, static))
    value = net(*obs)
    torch.testing.assert_close(value, torch.minimum(*alone), rtol=0, atol=1e-12)
    assert not torch.allclose(value, nearest(*obs))  # the minimum is the farther human's pair, not the nearest's
    only = torch.tensor([[False, True, False, False]])
    torch.testing.assert_close(net(obs[0], obs[1], only, static), alone[1], rtol=0, atol=1e-12)
    none = torch.zeros_like(mask)
    torch.testing.assert_close(net(obs[0], obs[1], none, static), nearest(obs[0], obs[1], none, static),
                               rtol=0, atol=1e-12)
    batched = net(*(x.expand(3, *x.shape[1:]).reshape(3, 1, *x.shape[1:]) for x in obs))  # (*b) = (3, 1)
    assert batched.shape == (3, 1, 1) and torch.allclose(batched, value.expand(3, 1, 1))
    del nearest.__dict__["pooling"]  # a network pickled before pair_pooling existed reads as nearest
    torch.testing.assert_close(nearest(*obs), alone[0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match=r"algo.pair_pooling='min'.*model/encoder=cadrl only"):
        make_value_network(make_env_config(["experiment=sarl_value", "env=tiny"]).model, to_env_config(cfg.env),
                           [], "min")


def test_train_humans_sets_the_demonstration_training_and_validation_envs(tmp_path) -> None:
    """algo.train_humans=1 (CrowdNav's CADRL): demonstrations and RL episodes see one human, the test protocol
    eval.humans (here 3); null leaves env.num_humans."""
    over = ["experiment=cadrl_value", *TINY[1:], f"run_dir={tmp_path}", "algo.il_episodes=4", "algo.il_num_envs=4",
            "algo.il_epochs=1", "env.num_static=0", "eval.humans=[3]", "eval.episodes=4", "eval.bootstrap=10",
            "eval.render_episodes=[]", "train.final_eval=true"]
    cfg = make_env_config(over)
    assert cfg.algo.train_humans == 1 and cfg.algo.pair_pooling == "min"
    assert training_config(cfg).env.num_humans == 1 and cfg.env.num_humans == 3
    assert training_config(make_env_config([*TINY, "env.num_static=0"])).env.num_humans == 3
    result = run_training(cfg)
    data = torch.load(tmp_path / "demonstrations.pt", weights_only=False)["data"]
    assert int(data[keys.AGENT_MASK].sum(-1).max()) == 1  # one human in every demonstration frame
    learner = make_value_learner(training_config(cfg))
    assert int(learner.env.reset()[keys.AGENT_MASK].sum(-1).max()) == 1
    assert result["finished"] and list(result["eval"]["settings"]) == ["3"]


def test_greedy_policy_takes_the_argmax() -> None:
    """V = -distance to goal: with no human near, the best action is full speed at the goal (robot frame:
    index 5); a human right ahead makes it a collision, and the policy turns away from it."""
    env_cfg = to_env_config(make_env_config(["env=tiny", "reward=crowdnav"]))
    net = lambda robot_rc, agents_rc, m, s: -robot_rc[:, 0:1]  # noqa: E731
    policy = ValuePolicy(LookaheadPolicy(net, env_cfg, 0.9, "robot"))
    robot, agents, mask, static = _scene()
    agents = agents.clone()
    agents[0, :2, 0] += 20.0  # both humans far away
    td = policy(_td(robot, agents, mask, static))
    assert int(td[keys.ACTION_INDEX]) == 5 == int(td[keys.ACTION_VALUES].argmax())
    torch.testing.assert_close(td[keys.ACTION], torch.tensor([[0.0, 1.0]]), atol=1e-6, rtol=0)  # up, at the goal
    agents[0, 0, :4] = torch.tensor([0.0, 0.7, 0.0, 0.0])  # a standing human straight ahead
    td = policy(_td(robot, agents, mask, static))
    values = td[keys.ACTION_VALUES][0]
    assert values[5] < -0.25 + 1e-6 and int(td[keys.ACTION_INDEX]) == int(values.argmax()) != 5
    assert int(td[keys.ACTION_INDEX]) > 0 and policy.module.commands(robot)[0, int(td[keys.ACTION_INDEX])].norm() > 0


def _td(robot, agents, mask, static):
    return TensorDict({keys.ROBOT_STATE: robot, keys.AGENTS: agents, keys.AGENT_MASK: mask,
                       keys.AGENT_IS_STATIC: static}, batch_size=[robot.shape[0]])


@pytest.mark.parametrize("override, field, allowed", [
    ("algo.gamma=1.5", "algo.gamma=1.5", "(0, 1]"),
    ("algo.batch_size=0", "algo.batch_size=0", ">= 1"),
    ("algo.epsilon_end=-0.1", "algo.epsilon_end=-0.1", "[0, 1]"),
    ("algo.rl_learning_rate=0", "algo.rl_learning_rate=0", "> 0"),
    ("algo.value_hidden=[0]", "algo.value_hidden=[0]", "integers >= 1"),
    ("algo.bootstrap_terminal=1", "algo.bootstrap_terminal=1", "true or false"),
    ("algo.rl_target=q", "algo.rl_target='q'", "td (CrowdNav), mc"),
    ("algo.store_timeouts=2", "algo.store_timeouts=2", "true or false"),
    ("algo.pair_pooling=max", "algo.pair_pooling='max'", "nearest, min"),
    ("algo.pair_pooling=min", "algo.pair_pooling='min'", "model/encoder=cadrl only"),
    ("algo.train_humans=0", "algo.train_humans=0", "an integer >= 1"),
    ("algo.optimizer=rmsprop", "algo.optimizer='rmsprop'", "sgd (CrowdNav), adam (RGL's code)"),
    ("env.robot.max_angular_speed=1.0", "env.robot.max_angular_speed=1.0", ">= that"),
])
def test_bad_values_fail_at_start_up(tmp_path, override: str, field: str, allowed: str) -> None:
    extra = ["env.robot.kinematics=unicycle"] if override.startswith("env.") else []
    cfg = make_env_config([*TINY, f"run_dir={tmp_path}", *extra, override])
    with pytest.raises(ValueError, match=re.escape(field)) as err:
        run_training(cfg)
    assert allowed in str(err.value) and not (tmp_path / "demonstrations.pt").exists()


def test_resume_continues_the_same_run(tmp_path, capsys) -> None:
    over = [*TINY, f"run_dir={tmp_path}", "algo.il_episodes=4", "algo.il_num_envs=4", "algo.il_epochs=1",
            "algo.train_episodes=8", "train.checkpoint_every=1", "train.max_iterations=1"]
    first = run_training(make_env_config(over))
    assert first["iteration"] == 1 and not first["finished"]
    demo_time = (tmp_path / "demonstrations.pt").stat().st_mtime_ns
    digest = checkpoint_digest(load_checkpoint(tmp_path / "checkpoint.pt"))
    capsys.readouterr()
    second = run_training(make_env_config(over))
    assert f"restored state digest {digest}" in capsys.readouterr().out
    assert second["resumed_from"] == 1 and second["iteration"] == 2 and second["finished"]
    assert (tmp_path / "demonstrations.pt").stat().st_mtime_ns == demo_time and (tmp_path / "policy.pt").exists()
    assert load_checkpoint(tmp_path / "checkpoint.pt")["episodes"] >= 8
    # policy.pt runs in the evaluation protocol as it is, deterministically (greedy)
    policy = load_policy(tmp_path / "policy.pt")
    assert isinstance(policy, ValuePolicy)
    cfg = make_env_config(over)
    runs = [evaluate_setting(policy, cfg, 3, 3, bootstrap=0) for _ in range(2)]
    assert runs[0][0]["episodes"] == 3 and torch.equal(runs[0][2]["robot"], runs[1][2]["robot"])
