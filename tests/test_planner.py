"""Deployable planner: the evaluation pipeline's actions from raw detections, crowd sizes, velocity estimate, export."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from navidiff import keys
from navidiff.deploy import deploy_policy_of
from navidiff.deploy.export import ExportError, PolicyCore, export_policy, load_exported, make_example_inputs
from navidiff.deploy.planner import NearestNeighbourTracker, Planner, SlotAssigner
from navidiff.deploy.policy import ObservationHistory
from navidiff.envs.factory import make_env, make_env_config
from navidiff.models.stages import PortHamiltonianStage
from navidiff.train.loop import make_models, make_train_env

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["env=tiny", "algo.num_envs=1", "model.encoder.d_model=16", "model.encoder.heads=2", "model.encoder.ffn=32",
        "env.randomize_attributes=true", "env.preference.social_distance_range=[0.2,0.6]",
        "env.preference.sides=[-1,0,1]", "env.preference.speed_fraction_range=[0.5,1.0]"]
DIFF = ["model/actor=diffusion", "model.actor.steps=10", "model.actor.leap=2", "model.actor.candidates=4"]


def _build(extra: list[str] = ()) -> tuple:
    """An untrained actor (weights perturbed so that actions vary) wrapped as a DeployPolicy, and its config."""
    cfg = make_env_config([*TINY, *extra])
    torch.manual_seed(0)
    actor, _ = make_models(cfg, make_train_env(cfg))
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    policy = deploy_policy_of(actor, cfg)
    return policy, OmegaConf.to_container(cfg, resolve=True)


@pytest.fixture(scope="module")
def gaussian() -> tuple:
    return _build()


@pytest.fixture(scope="module")
def record(gaussian) -> list[dict[str, torch.Tensor]]:
    """A bare-env episode run by the DeployPolicy: the world-frame observation and the action of each step."""
    policy, config = gaussian
    for seed in range(10, 40):  # the first scene whose episode lasts 15 steps
        env = make_env(config, batch_size=1, seed=seed, transforms=False)
        td, steps = env.reset(), []
        policy.reset()
        for _ in range(15):
            td = policy(td)
            steps.append({k: td[k][0].clone() for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK,
                                                        keys.AGENT_IS_STATIC, keys.PREFERENCE, keys.ACTION)})
            td = env.step(td)[keys.NEXT]
            if td[keys.DONE].any():
                break
        if len(steps) == 15:
            return steps
    raise AssertionError("no 15-step episode in 30 scenes")


def _raw(step: dict[str, torch.Tensor], velocities: bool = True) -> dict:
    """What a robot would feed the Planner at this step: odometry, tracked people, mapped obstacles."""
    r, a = (step[k].double().numpy() for k in (keys.ROBOT_STATE, keys.AGENTS))
    m, s = (step[k].numpy() for k in (keys.AGENT_MASK, keys.AGENT_IS_STATIC))
    people = a[m & ~s]
    return {"robot_state": r[[0, 1, 2, 3, 4, 8]], "goal": r[5:7], "preferences": step[keys.PREFERENCE].tolist(),
            "detections": people if velocities else people[:, [0, 1, 4]], "static": a[m & s][:, [0, 1, 4]]}


def _replay(planner: Planner, record: list, **kw) -> torch.Tensor:
    planner.reset()
    return torch.tensor([planner.act(**_raw(step, **kw)) for step in record])


def test_planner_matches_the_evaluation_pipeline(gaussian, record, tmp_path) -> None:
    """Raw detections with velocities -> the DeployPolicy's actions on the bare env, step by step."""
    policy, config = gaussian
    ref = torch.stack([s[keys.ACTION] for s in record])
    assert ref.std(0).min() > 0.05  # non-trivial actions
    got = _replay(Planner(policy, config, clip=False), record)
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=0)
    clipped = ref * (1.0 / ref.norm(dim=-1, keepdim=True).clamp_min(1.0))  # v_pref = 1: the simulator's disc
    torch.testing.assert_close(_replay(Planner(policy, config), record), clipped, atol=1e-5, rtol=0)
    torch.save({"policy": policy, "config": config}, tmp_path / "policy.pt")  # a run's policy.pt
    torch.testing.assert_close(_replay(Planner.from_checkpoint(tmp_path / "policy.pt", clip=False), record[:4]),
                               ref[:4], atol=1e-5, rtol=0)
    torch.save({"actor": policy.module[1].state_dict(), "config": config}, tmp_path / "checkpoint.pt")
    rebuilt = Planner.from_checkpoint(tmp_path / "checkpoint.pt", clip=False)  # actor rebuilt from the config
    torch.testing.assert_close(_replay(rebuilt, record[:4]), ref[:4], atol=1e-5, rtol=0)


def test_velocity_estimate_is_the_finite_difference() -> None:
    tracker, dt = NearestNeighbourTracker(gate=1.0), 0.25
    v = np.array([[0.8, 0.0], [0.0, -0.6], [0.5, 0.5]])
    p0 = np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 2.0]])
    ids0, vel0 = tracker.update(p0, dt)
    assert np.array_equal(vel0, np.zeros((3, 2))) and len(set(ids0)) == 3  # first sight: 0
    p1 = p0 + v * dt
    order = [2, 0, 1]  # another detection order: matched by position
    ids1, vel1 = tracker.update(np.vstack([p1[order], [[9.0, 9.0]]]), dt)
    np.testing.assert_allclose(vel1[:3], (p1 - p0)[order] / dt, atol=1e-12)
    assert ids1[:3] == [ids0[i] for i in order] and ids1[3] not in ids0 and np.array_equal(vel1[3], [0.0, 0.0])
    ids2, vel2 = tracker.update(p1[[0]] + [[0.3, 0.4]], dt=0.5)  # dt per call
    assert ids2 == [ids0[0]] and np.allclose(vel2, [[0.6, 0.8]])
    _, far = tracker.update(p1[[0]] + [[2.0, 0.0]], dt)  # outside the gate: a new track
    assert np.array_equal(far, [[0.0, 0.0]])
    by_id = NearestNeighbourTracker()
    by_id.update(p0, dt, ids=["a", "b", "c"])
    _, vel = by_id.update(p0[[1, 0]] + 2.0, dt, ids=["b", "a"])  # ids beat positions (a 2.8 m jump)
    np.testing.assert_allclose(vel, np.full((2, 2), 8.0))


def test_planner_estimates_velocities_when_absent(gaussian, record) -> None:
    planner = Planner(*gaussian)
    planner.reset()
    first = _raw(record[0], velocities=False)
    planner.act(**first)
    assert np.array_equal(planner.last_observation["velocities"], np.zeros((3, 2)))
    second = _raw(record[1], velocities=False)
    planner.act(**second)
    finite = (second["detections"][:, :2] - first["detections"][:, :2]) / 0.25
    np.testing.assert_allclose(planner.last_observation["velocities"], finite, atol=1e-9)
    agents = planner.last_observation[keys.AGENTS][0]
    torch.testing.assert_close(agents[:3, 2:4], torch.tensor(finite, dtype=torch.float32))


@pytest.mark.parametrize("people", [0, 3, 12])
def test_any_crowd_size_observes_the_nearest(gaussian, people) -> None:
    policy, config = gaussian
    planner = Planner(policy, config)  # N = 4 slots (3 humans + 1 static in env=tiny)
    gen = np.random.default_rng(people)
    for step in range(3):
        det = gen.uniform(-3, 3, size=(people, 4))
        vx, vy = planner.act([0.0, 0.0, 0.1, 0.0, 0.3], det, goal=(4.0, 0.0), static=[[1.0, 1.0]])
        obs = planner.last_observation
        assert np.isfinite([vx, vy]).all() and np.hypot(vx, vy) <= 1.0 + 1e-6
        ent = np.vstack([det[:, :2], [[1.0, 1.0]]])
        nearest = np.sort(np.linalg.norm(ent, axis=1))[:4]
        got = obs[keys.AGENTS][0, :, :2].double().norm(dim=-1)[obs[keys.AGENT_MASK][0]]
        np.testing.assert_allclose(np.sort(got.numpy()), nearest, atol=1e-6)
        assert int(obs[keys.AGENT_MASK].sum()) == min(people + 1, 4) and int(obs[keys.AGENT_IS_STATIC].sum()) == 1
        assert int(obs[keys.STEP_COUNT]) == step


def test_slots_are_stable_and_reused_after_a_gap() -> None:
    slots = SlotAssigner(4)
    assert slots.assign(["a", "b", "c"], np.array([1.0, 2.0, 3.0])).tolist() == [0, 1, 2]
    assert slots.assign(["c", "b", "d"], np.array([3.0, 2.0, 1.0])).tolist() == [2, 1, 3]  # a left: d avoids slot 0
    assert slots.assign(["b", "c", "d", "e"], np.ones(4)).tolist() == [1, 2, 3, 0]  # slot 0 empty one call: reused
    assert slots.assign(list("bcdef"), np.array([5.0, 1, 1, 1, 1])).tolist() == [-1, 2, 3, 0, 1]  # b farthest: dropped


@pytest.fixture(scope="module")
def exported(gaussian, tmp_path_factory) -> Path:
    """The Gaussian policy exported by `Planner.export` (N = 4 slots, T = 6, settings inside)."""
    return Planner(*gaussian).export(tmp_path_factory.mktemp("export") / "policy.pt2")


@pytest.mark.parametrize("extra", [[], DIFF], ids=["gaussian", "diffusion"])
def test_exported_policy_gives_the_eager_actions(gaussian, record, exported, tmp_path, extra) -> None:
    policy, config = gaussian if not extra else _build(extra)
    eager = Planner(policy, config, clip=False)
    path = exported if not extra else eager.export(tmp_path / "policy.pt2")
    exported = Planner.from_exported(path, clip=False)  # settings from the file
    assert (exported.slots, exported.history, exported.settings) == (4, 6, eager.settings)
    torch.testing.assert_close(_replay(exported, record), _replay(eager, record), atol=1e-5, rtol=0)
    torch.testing.assert_close(_replay(Planner.from_exported(path, config, clip=False), record, velocities=False),
                               _replay(eager, record, velocities=False), atol=1e-5, rtol=0)


def test_speed_cap_reaches_the_planner_eager_and_exported(gaussian, record, tmp_path) -> None:
    """``speed_cap=deploy`` (same weights): every step's action is the uncapped policy's, capped at the step's
    speed_fraction * v_pref, in the Planner on the DeployPolicy and on its export."""
    from navidiff.envs.speed_cap import cap_speed

    capped, config = _build(["speed_cap=deploy"])
    plain = _replay(Planner(gaussian[0], gaussian[1], clip=False), record)
    robot, pref = (torch.stack([s[k] for s in record]) for k in (keys.ROBOT_STATE, keys.PREFERENCE))
    want = cap_speed(plain, robot, pref)
    assert (want.norm(dim=-1) < plain.norm(dim=-1) - 0.05).sum() >= 3  # the cap binds on several steps
    eager = Planner(capped, config, clip=False)
    torch.testing.assert_close(_replay(eager, record), want, atol=1e-5, rtol=0)
    exported = Planner.from_exported(eager.export(tmp_path / "capped.pt2"), clip=False)
    torch.testing.assert_close(_replay(exported, record), want, atol=1e-5, rtol=0)


def test_export_loads_with_torch_alone(gaussian, record, exported, tmp_path) -> None:
    """The .pt2 runs in a fresh interpreter that imports only torch; same actions as the eager PolicyCore."""
    policy, _ = gaussian
    obs = ObservationHistory(6)
    inputs = []
    for t, s in enumerate(record):
        out = obs(*(s[k][None] for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC)),
                  torch.tensor([t]))
        inputs.append((*out[2:], s[keys.PREFERENCE][None]))
    with torch.no_grad():
        core = PolicyCore(policy.module[1], 6)
        expected = torch.cat([core(*x) for x in inputs])
    torch.testing.assert_close(torch.cat([load_exported(exported)(*x) for x in inputs]), expected, atol=1e-5, rtol=0)
    torch.save({"inputs": inputs, "expected": expected}, tmp_path / "io.pt")
    code = ("import sys, torch\n"
            "io = torch.load('io.pt')\n"
            f"m = torch.export.load({str(exported)!r}).module()\n"
            "got = torch.cat([m(*x) for x in io['inputs']])\n"
            "assert torch.allclose(got, io['expected'], atol=1e-5, rtol=0), (got, io['expected'])\n"
            "bad = sorted(k for k in sys.modules if k.split('.')[0] in "
            "('navidiff', 'hydra', 'omegaconf', 'tensordict', 'torchrl'))\n"
            "assert not bad, bad\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                         env={"PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]


def test_port_hamiltonian_policy_exports_on_its_fast_path_only(record, tmp_path) -> None:
    policy, config = _build(["model/ph=port_hamiltonian"])
    planner = Planner(policy, config)
    assert np.isfinite(planner.act([0.0, 0.0, 0.0, 0.0], [[1.0, 0.5], [2.0, -1.0]], goal=(3.0, 0.0))).all()
    exported = Planner.from_exported(planner.export(tmp_path / "ph.pt2"), clip=False)  # closed-form dH/dx
    eager = Planner(policy, config, clip=False)
    torch.testing.assert_close(_replay(exported, record), _replay(eager, record), atol=1e-5, rtol=0)
    stage = next(m for m in policy.modules() if isinstance(m, PortHamiltonianStage))
    stage.layer.fast = False  # the autograd reference path cannot be captured
    with pytest.raises(ExportError, match="reference path.*torch.autograd.grad.*Planner.from_checkpoint"):
        export_policy(policy, make_example_inputs(6, 4), tmp_path / "ph_ref.pt2")


def test_bad_inputs_fail_with_the_field(gaussian, tmp_path) -> None:
    planner = Planner(*gaussian)
    with pytest.raises(ValueError, match="detections: expected shape"):
        planner.act([0.0, 0.0, 0.0, 0.0], np.zeros((2, 6)), goal=(1.0, 0.0))
    with pytest.raises(ValueError, match="robot_state"):
        planner.act([0.0, 0.0], None, goal=(1.0, 0.0))
    with pytest.raises(FileNotFoundError, match="nothing.pt"):
        Planner.from_checkpoint(tmp_path / "nothing.pt")
    # nothing non-finite or out of range reaches the policy (it would command NaN)
    ok = dict(robot_state=[0.0, 0.0, 0.0, 0.0], detections=[[1.0, 0.5]], goal=(3.0, 0.0))
    for field, value, match in (
            ("detections", [[np.nan, 0.5]], r"detections: non-finite value nan at index \(0, 0\)"),
            ("robot_state", [0.0, np.inf, 0.0, 0.0], "robot_state: non-finite value inf"),
            ("goal", (np.nan, 0.0), "goal: non-finite value nan"),
            ("goal", (1.0,), r"goal: expected \(gx, gy\)"),
            ("preferences", [1.0], "preferences: .1.0. has 1 values; expected 3"),
            ("preferences", [50.0, 7.0, -3.0], r"social_distance 50 m is outside \[0, 3\] m"),
            ("preferences", [0.5, 7.0, 1.0], "passing_side 7 must be -1"),
            ("preferences", [0.5, 0.0, -3.0], r"speed_fraction -3 must be in \(0, 1\]"),
            ("static", [[1.0, np.nan]], "static: non-finite")):
        with pytest.raises(ValueError, match=match):
            planner.act(**{**ok, field: value})
    assert np.isfinite(planner.act(**ok, preferences=[0.5, -1, 0.8])).all()


def test_ros2_node_help_runs_without_rclpy() -> None:
    out = subprocess.run([sys.executable, "recipes/ros2_planner_node.py", "--help"], cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=60, env={"PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "rclpy" in out.stdout and "--checkpoint" in out.stdout


def test_command_text_sets_goal_and_preference_and_warns(gaussian, tmp_path) -> None:
    """Planner.command: text -> goal + I_C for act(); warns for a policy that ignores I_C and out-of-range values."""
    import warnings

    from navidiff.language import CommandError, RuleParser
    from navidiff.deploy.planner import reads_preference

    parser = RuleParser({"door": (0.0, 4.0)})
    navistar = Planner(*gaussian)  # a Gaussian actor without PH / diffusion: does not read the preference
    assert reads_preference(navistar.policy) is False
    with pytest.raises(ValueError, match="no goal"):
        navistar.act([0.0, 0.0, 0.0, 0.0], None)
    with pytest.warns(UserWarning, match="does not read the preference"):
        navistar.command("go to the door slowly", parser)
    assert navistar.goal == (0.0, 4.0) and navistar.preference[2] == pytest.approx(0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        navistar.command("go to the door", parser)  # a goal alone: nothing to warn about
    policy, config = _build(["model/ph=port_hamiltonian"])
    ph = Planner(policy, config, clip=False)
    assert reads_preference(ph.policy) is True
    cmd = ph.command("go to the door, keep 40 cm from people and pass on the left", parser)
    default_speed = ph.settings.preference[2]  # unmentioned: the config's default
    assert cmd.place == "door" and ph.preference == (pytest.approx(0.4), -1.0, default_speed)
    state, people = [0.0, 0.0, 0.0, 0.0], [[0.3, 0.6], [-0.5, 1.5]]
    ph.reset()
    by_command = ph.act(state, people)
    ph.reset()
    explicit = ph.act(state, people, goal=(0.0, 4.0), preferences=[ph.preference[0], -1.0, default_speed])
    assert by_command == explicit  # act() without goal / preferences uses the command's
    ph.reset()
    assert ph.act(state, people, goal=(0.0, 4.0), preferences=[0.6, 1.0, 1.0]) != explicit  # I_C is read
    with pytest.warns(UserWarning, match="social_distance 1.5 m .trained on 0.2-0.6 m."):
        ph.command("give people plenty of space", parser)  # 1.5 m: outside the trained 0.2-0.6 m
    assert ph.goal == (0.0, 4.0)  # a command without a goal keeps the current one
    with pytest.raises(CommandError, match="unknown place 'moon'"):
        ph.command("go to the moon", parser)
    exported = Planner.from_exported(ph.export(tmp_path / "ph.pt2"))
    assert reads_preference(exported.policy) is True and exported.settings.trained_preference == (
        (0.2, 0.6), (-1, 0, 1), (0.5, 1.0))


def _fake_ros(script):
    """Minimal stand-ins for rclpy and the message packages the node imports; ``rclpy.spin(node)`` runs
    ``script(node)`` instead of an executor. Returns the modules to put in ``sys.modules``."""
    import types
    from types import SimpleNamespace as NS

    def msg(**fields):
        return lambda: NS(**{k: v() if callable(v) else v for k, v in fields.items()})

    vec = msg(x=0.0, y=0.0, z=0.0)
    twist = msg(linear=vec, angular=vec)
    stamp = msg(sec=0, nanosec=0)

    class Node:
        def __init__(self, name):
            self.name, self.subs, self.timers, self.published, self.logs = name, {}, [], [], []

        def create_subscription(self, kind, topic, callback, depth):
            self.subs[topic] = callback

        def create_publisher(self, kind, topic, depth):
            return NS(publish=self.published.append)

        def create_timer(self, period, callback):
            self.timers.append(callback)

        def get_logger(self):
            return NS(info=lambda m: self.logs.append(("info", m)), warning=lambda m: self.logs.append(("warning", m)),
                      error=lambda m: self.logs.append(("error", m)))

        def destroy_node(self):
            pass

    rclpy = types.ModuleType("rclpy")
    rclpy.init, rclpy.shutdown, rclpy.spin = (lambda: None), (lambda: None), script
    node_mod = types.ModuleType("rclpy.node")
    node_mod.Node = Node
    geo = types.ModuleType("geometry_msgs.msg")
    geo.Twist, geo.PoseArray, geo.PoseStamped = twist, msg(header=msg(stamp=stamp), poses=list), msg(pose=msg(position=vec))
    nav = types.ModuleType("nav_msgs.msg")
    nav.Odometry = msg(pose=msg(pose=msg(position=vec, orientation=msg(x=0.0, y=0.0, z=0.0, w=1.0))),
                       twist=msg(twist=twist))
    std = types.ModuleType("std_msgs.msg")
    std.String = msg(data="")
    mods = {"rclpy": rclpy, "rclpy.node": node_mod, "geometry_msgs": types.ModuleType("geometry_msgs"),
            "geometry_msgs.msg": geo, "nav_msgs": types.ModuleType("nav_msgs"), "nav_msgs.msg": nav,
            "std_msgs": types.ModuleType("std_msgs"), "std_msgs.msg": std}
    return mods, NS(geo=geo, nav=nav, std=std)


def test_ros2_node_turns_messages_into_twists_and_publishes_zero_on_bad_input(gaussian, tmp_path, monkeypatch) -> None:
    """recipes/ros2_planner_node.py's main() against a fake rclpy: odometry, a goal and people in, a
    non-zero Twist out that equals Planner.act's command in the robot frame; a NaN detection gives a zero
    Twist and an error log; an unparsable command is logged and ignored; the node stops the robot on exit."""
    import importlib.util
    from types import SimpleNamespace as NS

    policy, config = gaussian
    torch.save({"policy": policy, "config": config}, tmp_path / "policy.pt")
    seen = {}

    def script(node):
        m = seen["msgs"]
        odom = m.nav.Odometry()
        odom.pose.pose.position.x, odom.pose.pose.position.y = -1.0, 0.0
        node.subs["/odom"](odom)
        goal = m.geo.PoseStamped()
        goal.pose.position.x, goal.pose.position.y = 2.0, 0.0
        node.subs["/goal_pose"](goal)
        people = m.geo.PoseArray()
        people.poses = [NS(position=NS(x=0.5, y=0.3, z=0.0))]
        node.subs["/people"](people)
        node.timers[0]()  # one control step
        seen["first"] = node.published[-1]
        node.subs["/navidiff/command"](NS(data="go to the moon"))  # refused, logged, nothing changes
        people.poses = [NS(position=NS(x=float("nan"), y=0.3, z=0.0))]
        node.subs["/people"](people)
        node.timers[0]()
        seen["bad"], seen["logs"], seen["node"] = node.published[-1], list(node.logs), node

    mods, seen["msgs"] = _fake_ros(script)
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("ros2_node", REPO_ROOT / "recipes" / "ros2_planner_node.py")
    node_mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(node_mod)
    node_mod.main(["--checkpoint", str(tmp_path / "policy.pt")])

    planner = Planner.from_checkpoint(tmp_path / "policy.pt")  # the same first step, by hand
    vx, vy = planner.act({"px": -1.0, "py": 0.0, "vx": 0.0, "vy": 0.0, "theta": 0.0},
                         np.array([[0.5, 0.3, 0.0, 0.0]]), (2.0, 0.0))
    first = seen["first"]
    assert abs(first.linear.x) + abs(first.linear.y) > 1e-3  # the robot is told to move
    np.testing.assert_allclose([first.linear.x, first.linear.y], [vx, vy], atol=1e-5)  # yaw 0: frames coincide
    bad = seen["bad"]
    assert (bad.linear.x, bad.linear.y, bad.angular.z) == (0.0, 0.0, 0.0)
    levels = [level for level, _ in seen["logs"]]
    assert "warning" in levels and any("moon" in m for _, m in seen["logs"])
    assert any(level == "error" and "publishing zero velocity" in m for level, m in seen["logs"])
    last = seen["node"].published[-1]  # published in main()'s finally: stop on the way out
    assert (last.linear.x, last.linear.y, last.angular.z) == (0.0, 0.0, 0.0)
