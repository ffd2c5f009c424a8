"""Learned reward: BT loss, known-reward recovery, early stopping, disagreement, features, relabelling."""
from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, TransformedEnv

from navidiff.envs.action_frame import RobotCentricAction
from navidiff.envs.factory import make_env, make_env_config
from navidiff.keys import (
    ACTION, AGENT_IS_STATIC, AGENT_MASK, AGENTS, DONE, ENV_REWARD, NEXT, PREFERENCE, REWARD, ROBOT_STATE, STEP_COUNT,
)
from navidiff.rlhf.reward_model import (
    ABSORBING, RewardModel, RewardRelabel, bt_loss, feature_layout, relabel_buffer, reward_feature_dim,
    reward_features,
)

pytestmark = pytest.mark.usefixtures("one_thread")

LAYOUT = feature_layout(5)


# --- Bradley-Terry loss --------------------------------------------------------------------------
def test_bt_loss_hand_numbers_equal_target_and_gradient_sign() -> None:
    r_left = torch.tensor([[0.5, 0.5, 0.0], [0.1, 0.2, 0.2]])  # returns 1.0, 0.5
    r_right = torch.tensor([[0.1, 0.1, 0.0], [1.0, 0.5, 0.5]])  # returns 0.2, 2.0
    pref = torch.tensor([0.0, 1.0])  # pair 0: left better, pair 1: right better
    want = 0.5 * (-math.log(1 / (1 + math.exp(-0.8))) - math.log(1 / (1 + math.exp(-1.5))))
    assert math.isclose(float(bt_loss(r_left, r_right, pref)), want, rel_tol=1e-6)
    # returns (P,) give the same value as per-step rewards (P, H)
    assert math.isclose(float(bt_loss(r_left.sum(-1), r_right.sum(-1), pref)), want, rel_tol=1e-6)

    # 0.5 = "equal": the mean of both directions, symmetric in the two segments
    half = torch.full((2,), 0.5)
    d = r_left.sum(-1) - r_right.sum(-1)
    sym = (0.5 * (F.softplus(-d) + F.softplus(d))).mean()
    assert math.isclose(float(bt_loss(r_left, r_right, half)), float(sym), rel_tol=1e-6)
    assert math.isclose(float(bt_loss(r_left, r_right, half)), float(bt_loss(r_right, r_left, half)), rel_tol=1e-6)

    # descending the loss raises the preferred segment's return and lowers the other's
    rl, rr = r_left.clone().requires_grad_(), r_right.clone().requires_grad_()
    bt_loss(rl, rr, pref).backward()
    assert (rl.grad[0] < 0).all() and (rr.grad[0] > 0).all()
    assert (rl.grad[1] > 0).all() and (rr.grad[1] < 0).all()
    with pytest.raises(ValueError):
        bt_loss(r_left, r_right, torch.zeros(3))


# --- training on synthetic segments with a known reward ------------------------------------------
F_SYN, H_SYN = 16, 20


def _r_star(f: torch.Tensor) -> torch.Tensor:
    return -torch.linalg.vector_norm(f[..., 0:2], dim=-1) + 0.5 * f[..., 2] * f[..., 3] - 0.1 * f[..., 4] ** 2


def _walks(n: int, g: torch.Generator, dim: int = F_SYN, h: int = H_SYN) -> torch.Tensor:
    """(n, h, dim) random walks: start N(0, 0.5^2), steps N(0, 0.15^2) (r* mostly inside tanh's range)."""
    start = 0.5 * torch.randn(n, 1, dim, generator=g)
    return start + (0.15 * torch.randn(n, h, dim, generator=g)).cumsum(1)


def _oracle_pairs(n: int, g: torch.Generator, reward=_r_star, dim: int = F_SYN, h: int = H_SYN):
    left, right = _walks(n, g, dim, h), _walks(n, g, dim, h)
    return left, right, (reward(right).sum(-1) > reward(left).sum(-1)).float()


def _spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = a.argsort().argsort().double(), b.argsort().argsort().double()
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float((ra * rb).sum() / (ra.norm() * rb.norm()))


def test_recovers_known_reward_from_oracle_preferences() -> None:
    g = torch.Generator().manual_seed(0)
    left, right, prefs = _oracle_pairs(3000, g)
    # CI-sized: width 64 instead of B-Pref's 256 (15x cheaper), so 3000 labels fit in the time budget
    model = RewardModel(F_SYN, hidden=64, generator=torch.Generator().manual_seed(1))
    hist = model.train(left, right, prefs, epochs=20, batch=32, val_fraction=0.2, patience=20,
                       generator=torch.Generator().manual_seed(2))
    assert hist["loss"][-1] < hist["loss"][0]
    fresh_l, fresh_r, fresh_p = _oracle_pairs(2000, g)
    acc = model.accuracy(fresh_l, fresh_r, fresh_p)
    steps = _walks(500, g).reshape(-1, F_SYN)
    rho = _spearman(model.predict(steps), _r_star(steps))
    print(f"recovery: held-out accuracy {acc:.3f}, per-step Spearman {rho:.3f}, epochs {len(hist['loss'])}")
    assert acc >= 0.9
    assert rho >= 0.8


def test_early_stopping_at_target_accuracy() -> None:
    g = torch.Generator().manual_seed(3)
    left, right, prefs = _oracle_pairs(300, g, reward=lambda f: f[..., 0], dim=4, h=5)
    model = RewardModel(4, hidden=32, generator=torch.Generator().manual_seed(4))
    hist = model.train(left, right, prefs, epochs=200, batch=32, target_acc=0.9, patience=200,
                       generator=torch.Generator().manual_seed(5))
    assert hist["stop"] == "target" and len(hist["loss"]) < 200
    assert hist["val_acc"][-1] > 0.9 and hist["best_epoch"] == len(hist["loss"]) - 1
    v = hist["val_idx"]
    assert model.accuracy(left[v], right[v], prefs[v]) == hist["val_acc"][-1]


def test_early_stopping_on_patience_restores_best_weights() -> None:
    g = torch.Generator().manual_seed(6)
    left, right = _walks(200, g, 4, 5), _walks(200, g, 4, 5)
    prefs = torch.randint(0, 2, (200,), generator=g).float()  # coin flips: held-out accuracy only drifts
    model = RewardModel(4, hidden=32, generator=torch.Generator().manual_seed(7))
    hist = model.train(left, right, prefs, epochs=200, batch=32, val_fraction=0.3, patience=3,
                       generator=torch.Generator().manual_seed(8))
    best = hist["best_epoch"]
    assert hist["stop"] == "patience" and len(hist["loss"]) == best + 1 + 3
    assert hist["best_acc"] == max(hist["val_acc"]) == hist["val_acc"][best]
    assert hist["val_acc"][-1] < hist["best_acc"]  # so the check below tells the restored weights apart
    v = hist["val_idx"]
    assert model.accuracy(left[v], right[v], prefs[v]) == hist["best_acc"]


# --- query selection ----------------------------------------------------------------------------
def test_disagreement_nonnegative_zero_for_copies_and_selection() -> None:
    g = torch.Generator().manual_seed(9)
    left, right = _walks(40, g, 6, 5), _walks(40, g, 6, 5)
    model = RewardModel(6, hidden=32, generator=torch.Generator().manual_seed(10))
    d = model.disagreement(left, right)
    assert d.shape == (40,) and (d >= 0).all() and (d > 0).any()
    top = model.select_by_disagreement(left, right, 7)
    assert torch.equal(top, d.argsort(descending=True)[:7])
    assert model.select_by_disagreement(left, right, 100).shape == (40,)
    for member in model.ensemble.members[1:]:
        member.load_state_dict(model.ensemble.members[0].state_dict())
    assert torch.allclose(model.disagreement(left, right), torch.zeros(40), atol=1e-7)


# --- reward features ----------------------------------------------------------------------------
def _scene(b: int, n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    u = lambda *s: torch.rand(*s, generator=g)  # noqa: E731
    robot = torch.cat([8 * u(b, 2) - 4, u(b, 2) - 0.5, torch.full((b, 1), 0.3), 8 * u(b, 2) - 4,
                       0.5 + u(b, 1), 6 * u(b, 1) - 3], dim=-1)
    agents = torch.cat([8 * u(b, n, 2) - 4, u(b, n, 2) - 0.5, 0.2 + 0.3 * u(b, n, 1)], dim=-1)
    return {ROBOT_STATE: robot, AGENTS: agents, AGENT_MASK: u(b, n) < 0.7, AGENT_IS_STATIC: u(b, n) < 0.3,
            PREFERENCE: u(b, 3), ACTION: u(b, 2) - 0.5}


def _feats(s: dict[str, torch.Tensor], **kw) -> torch.Tensor:
    return reward_features(s[ROBOT_STATE], s[AGENTS], s[AGENT_MASK], s[AGENT_IS_STATIC], s[PREFERENCE],
                           s[ACTION], **kw)


def test_reward_features_shapes_and_hand_case() -> None:
    assert reward_feature_dim(5) == 57 and LAYOUT["absorbing"].stop == 57
    s = _scene(6, 4, torch.Generator().manual_seed(11))
    segs = {k: v.reshape(2, 3, *v.shape[1:]) for k, v in s.items()}
    absorbing = torch.tensor([[False, False, True], [False, True, True]])
    f = _feats(segs, absorbing=absorbing)
    assert f.shape == (2, 3, 57)
    assert torch.equal(f[..., -1], absorbing.float())
    assert torch.allclose(f.reshape(6, 57)[:, :-1], _feats(s)[:, :-1])
    assert reward_features(*[segs[k] for k in (ROBOT_STATE, AGENTS, AGENT_MASK, AGENT_IS_STATIC, PREFERENCE, ACTION)],
                           k=2).shape == (2, 3, reward_feature_dim(2))

    robot = torch.tensor([[1.0, 1.0, 0.0, 0.5, 0.3, 1.0, 5.0, 1.0, math.pi / 2]])  # goal straight up
    agents = torch.tensor([[[1.0, 4.0, 0.0, 0.0, 0.3],  # human ahead, far
                            [1.0, 3.0, 1.0, 0.0, 0.4],  # human ahead, nearer, walking to the robot's right
                            [0.0, 1.0, 0.0, 0.0, 0.5],  # static obstacle on the left
                            [1.0, 1.5, 0.0, 0.0, 0.3]]])  # padding, would be nearest
    mask = torch.tensor([[True, True, True, False]])
    is_static = torch.tensor([[False, False, True, False]])
    f = reward_features(robot, agents, mask, is_static, torch.zeros(1, 3), torch.zeros(1, 2))[0]
    humans = f[LAYOUT["humans"]].reshape(5, 7)
    torch.testing.assert_close(humans[0], torch.tensor([2.0, 0.0, 0.0, -1.0, 0.4, 1.3, 1.0]))
    torch.testing.assert_close(humans[1], torch.tensor([3.0, 0.0, 0.0, 0.0, 0.3, 2.4, 1.0]))
    assert torch.equal(humans[2:], torch.zeros(3, 7))
    torch.testing.assert_close(f[LAYOUT["static"]], torch.tensor([0.0, 1.0, 0.0, 0.0, 0.5, 0.2, 1.0]))
    torch.testing.assert_close(f[LAYOUT["robot"]][:6], torch.tensor([4.0, 1.0, 0.0, 0.3, 0.5, 0.0]))


def test_reward_features_invariant_to_agent_order_and_padding() -> None:
    g = torch.Generator().manual_seed(12)
    s = _scene(32, 9, g)
    base = _feats(s)
    perm = torch.randperm(9, generator=g)
    permuted = dict(s, **{AGENTS: s[AGENTS][:, perm], AGENT_MASK: s[AGENT_MASK][:, perm],
                          AGENT_IS_STATIC: s[AGENT_IS_STATIC][:, perm]})
    assert torch.equal(_feats(permuted), base)
    pad = ~s[AGENT_MASK]
    garbage = dict(s, **{AGENTS: torch.where(pad.unsqueeze(-1), torch.full_like(s[AGENTS], float("nan")), s[AGENTS]),
                         AGENT_IS_STATIC: torch.where(pad, ~s[AGENT_IS_STATIC], s[AGENT_IS_STATIC])})
    assert torch.equal(_feats(garbage), base)
    flags = base[:, LAYOUT["humans"]].reshape(32, 5, 7)[..., 6]
    real_humans = (s[AGENT_MASK] & ~s[AGENT_IS_STATIC]).sum(-1).clamp(max=5)
    assert torch.equal(flags.sum(-1).long(), real_humans)
    assert (flags[:, :-1] >= flags[:, 1:]).all()  # present slots come first


def test_action_rotated_into_goal_frame_and_normalised() -> None:
    s = _scene(16, 3, torch.Generator().manual_seed(13))
    robot = s[ROBOT_STATE]
    to_goal = robot[:, 5:7] - robot[:, 0:2]
    unit = to_goal / to_goal.norm(dim=-1, keepdim=True)
    speed = torch.linspace(0.1, 1.2, 16).unsqueeze(-1)
    v_pref = robot[:, 7:8]
    act = _feats(dict(s, **{ACTION: speed * unit}))[:, LAYOUT["action"]]
    torch.testing.assert_close(act, torch.cat([speed / v_pref, torch.zeros_like(speed)], -1), atol=1e-5, rtol=0)
    left = torch.stack([-unit[:, 1], unit[:, 0]], -1)  # 90 degrees counter-clockwise from the goal direction
    act = _feats(dict(s, **{ACTION: speed * left}))[:, LAYOUT["action"]]
    torch.testing.assert_close(act, torch.cat([torch.zeros_like(speed), speed / v_pref], -1), atol=1e-5, rtol=0)
    robot_frame = _feats(s, action_frame="robot")[:, LAYOUT["action"]]
    torch.testing.assert_close(robot_frame, s[ACTION] / v_pref)
    with pytest.raises(ValueError, match="action_frame"):
        _feats(s, action_frame="body")
    td = TensorDict(s, batch_size=[16])
    with pytest.raises(KeyError, match="agent_is_static"):
        RewardModel().features(td.exclude(AGENT_IS_STATIC))


# --- relabelling --------------------------------------------------------------------------------
def _transitions(b: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    s, nxt = _scene(b, 5, g), _scene(b, 5, g)
    nxt = {k: v for k, v in nxt.items() if k != ACTION}
    nxt.update({REWARD: torch.randn(b, 1, generator=g), DONE: torch.rand(b, 1, generator=g) < 0.2})
    return TensorDict({**s, STEP_COUNT: torch.arange(b), NEXT: nxt}, batch_size=[b])


def _assert_relabelled(new: TensorDict, old: TensorDict, model: RewardModel, frame: str) -> None:
    want = model.predict(model.features(old, action_frame=frame)).unsqueeze(-1)
    torch.testing.assert_close(new[NEXT, REWARD], want, atol=1e-6, rtol=0)  # chunked matmuls round differently
    assert not torch.isclose(new[NEXT, REWARD], old[NEXT, REWARD]).any()
    others = [k for k in old.keys(True, True) if k != (NEXT, REWARD)]
    assert sorted(map(str, new.keys(True, True))) == sorted(map(str, old.keys(True, True)))
    for key in others:
        assert new[key].dtype == old[key].dtype and torch.equal(new[key], old[key]), key


def test_relabel_plain_tensordict_chunked() -> None:
    model = RewardModel(generator=torch.Generator().manual_seed(14))
    td = _transitions(10, 15)
    old = td.clone()
    assert relabel_buffer(td, model, chunk=3, action_frame="robot") is td
    _assert_relabelled(td, old, model, "robot")
    offline = RewardRelabel(model, action_frame="robot")(old.clone())  # the transform's offline path
    torch.testing.assert_close(offline[NEXT, REWARD], td[NEXT, REWARD], atol=1e-6, rtol=0)


def test_relabel_lazy_tensor_storage_replay_buffer() -> None:
    model = RewardModel(generator=torch.Generator().manual_seed(16))
    td = _transitions(10, 17)
    rb = ReplayBuffer(storage=LazyTensorStorage(16))  # not full: only the 10 stored rows exist
    rb.extend(td)
    relabel_buffer(rb, model, chunk=4)
    assert len(rb) == 10
    _assert_relabelled(rb.storage[:], td, model, "world")


@pytest.mark.parametrize("env_frame, stored_frame", [("world", "robot"), ("executed", "executed")])
def test_relabel_transform_in_env_matches_stored_transitions(env_frame: str, stored_frame: str) -> None:
    model = RewardModel(generator=torch.Generator().manual_seed(18))
    base = make_env(make_env_config(), batch_size=3, seed=0, transforms=False)
    env = TransformedEnv(base, Compose(RobotCentricAction(), RewardRelabel(model, action_frame=env_frame)))
    g = torch.Generator().manual_seed(19)

    def policy(td: TensorDict) -> TensorDict:
        return td.set(ACTION, torch.rand(*td.batch_size, 2, generator=g) - 0.5)

    rollout = env.rollout(4, policy, break_when_any_done=False)
    assert rollout[NEXT, REWARD].shape == (3, 4, 1)
    # the transform sees world-frame actions (after RobotCentricAction's inverse); the rollout stores
    # robot-frame ones; "executed" reads ("next", ROBOT_STATE) velocities, as navidiff.rlhf.segments does
    want = model.predict(model.features(rollout, action_frame=stored_frame)).unsqueeze(-1)
    torch.testing.assert_close(rollout[NEXT, REWARD], want, atol=1e-5, rtol=0)
    relabelled = relabel_buffer(rollout.clone().reshape(-1), model, chunk=5, action_frame=stored_frame)
    torch.testing.assert_close(relabelled[NEXT, REWARD], want.reshape(-1, 1), atol=1e-5, rtol=0)
    if env_frame == "executed":
        executed = rollout[NEXT, ROBOT_STATE][..., 2:4]
        assert torch.equal(model.features(rollout, action_frame="executed"), model.features(
            rollout.clone().set(ACTION, executed), action_frame="world"))


def test_state_dict_roundtrip_and_config_check() -> None:
    g = torch.Generator().manual_seed(20)
    left, right, prefs = _oracle_pairs(64, g, reward=lambda f: f[..., 0], dim=reward_feature_dim(2), h=4)
    model = RewardModel(k=2, hidden=32, generator=torch.Generator().manual_seed(21))
    model.train(left, right, prefs, epochs=1, generator=torch.Generator().manual_seed(22))
    copy = RewardModel.from_state_dict(model.state_dict())
    assert torch.equal(copy.predict(left), model.predict(left))
    assert copy.optimizer.state_dict()["state"].keys() == model.optimizer.state_dict()["state"].keys()
    with pytest.raises(ValueError, match="hidden"):
        RewardModel(k=2, hidden=16).load_state_dict(model.state_dict())
    assert ABSORBING == "absorbing"


# --- residual on the env reward, compliance inputs, the linear net (experiment=navidiff's reward) --------------
def test_bt_loss_offset_is_a_known_part_of_the_logit() -> None:
    r_left, r_right = torch.tensor([1.0, 0.5]), torch.tensor([0.2, 2.0])
    pref, offset = torch.tensor([0.0, 1.0]), torch.tensor([1.5, -3.0])  # logits 0.7, -1.5
    want = 0.5 * (math.log(1 + math.exp(0.7)) + math.log(1 + math.exp(1.5)))
    assert math.isclose(float(bt_loss(r_left, r_right, pref, offset)), want, rel_tol=1e-6)
    assert math.isclose(float(bt_loss(r_left + 2.0, r_right - 1.0, pref, offset + 3.0)),
                        float(bt_loss(r_left, r_right, pref, offset)), rel_tol=1e-6)


def _compliance_pairs(n: int, g: torch.Generator, weights: torch.Tensor, h: int = 10):
    """Oracle pairs of segments whose true return is env + weights . compliance (the layout of
    ``reward_features(..., compliance=True)``; the other inputs are noise)."""
    dim, sl = reward_feature_dim(5, True), feature_layout(5, True)["compliance"]

    def side(count: int):
        f = torch.randn(count, h, dim, generator=g)
        f[..., sl] = torch.rand(count, h, 3, generator=g) * torch.tensor([0.6, 1.0, 2.0])
        env = torch.randn(count, h, generator=g) * 0.3
        return f, env, env.sum(-1) + (f[..., sl] @ weights).sum(-1)

    (fl, el, tl), (fr, er, tr) = side(n), side(n)
    return fl, fr, (tr > tl).float(), er.sum(-1) - el.sum(-1)


def test_linear_residual_recovers_the_teachers_weights_from_oracle_labels() -> None:
    """net=linear on the compliance inputs, the env-return difference in the logit: 300 oracle labels give
    back the teacher's per-step weights (navidiff-pref-v1 at dt 0.25: -2.5 per m short, -0.25 per unit of
    speed deviation, -0.25 per wrong-side pass) and rank fresh pairs as the teacher does."""
    g = torch.Generator().manual_seed(30)
    true_w = torch.tensor([-2.5, -0.25, -0.25])
    left, right, prefs, offset = _compliance_pairs(300, g, true_w)
    model = RewardModel(k=5, compliance=True, net="linear", zero_output=True, lr=1e-2,
                        generator=torch.Generator().manual_seed(31))
    assert float(model.predict(left).abs().max()) == 0.0  # starts as the env reward
    hist = model.train(left, right, prefs, epochs=200, batch=128, target_acc=1.0, patience=30, offset=offset,
                       generator=torch.Generator().manual_seed(32))
    w = torch.stack([m[0].weight[0] for m in model.ensemble.members]).mean(0).detach()
    fl, fr, fp, fo = _compliance_pairs(2000, g, true_w)
    acc = model.accuracy(fl, fr, fp, fo)
    env_only = float(((fo > 0).float() == fp).float().mean())
    print(f"linear residual: weights {w.tolist()}, fresh accuracy {acc:.3f} (env reward alone {env_only:.3f}), "
          f"epochs {len(hist['loss'])}")
    assert (w < 0).all() and float(w[0]) < float(w[1:].min())  # the distance term weighs most, as the teacher's
    torch.testing.assert_close(w, true_w, atol=0.1, rtol=0.35)  # got [-1.76, -0.30, -0.26]
    assert acc >= 0.94 and acc > env_only + 0.2  # got 0.956 (the env reward alone: 0.690)


def test_residual_relabel_adds_the_kept_env_reward_and_needs_it() -> None:
    model = RewardModel(k=5, compliance=True, net="linear", generator=torch.Generator().manual_seed(33))
    td = _transitions(6, 34)
    env_r = torch.linspace(-1, 1, 6).unsqueeze(-1)
    td.set((NEXT, ENV_REWARD), env_r)
    out = relabel_buffer(td.clone(), model, residual=True)
    want = model.predict(model.features(td)).unsqueeze(-1) + env_r
    torch.testing.assert_close(out[NEXT, REWARD], want)
    with pytest.raises(KeyError, match="env_reward"):
        relabel_buffer(td.exclude((NEXT, ENV_REWARD)), model, residual=True)
    with pytest.raises(ValueError, match="exclusive"):
        RewardRelabel(model, terminal=(10.0, -20.0), residual=True)
    with pytest.raises(ValueError, match=r"net='linear'.*linear needs compliance=True"):
        RewardModel(net="linear")
    with pytest.raises(ValueError, match="feature_dim=60, this model has 57"):  # another input layout
        RewardModel(k=5).load_state_dict(model.state_dict())
    assert torch.equal(RewardModel.from_state_dict(model.state_dict()).predict(model.features(td)),
                       model.predict(model.features(td)))


def test_loss_selection_recovers_a_bradley_terry_teachers_weights() -> None:
    """A linear residual on 3 compliance inputs, labels drawn from a Bradley-Terry teacher with weights
    (-2, -0.5, -1) on top of a known offset (1000 pairs of 10 steps): keeping the epoch of the best held-out
    loss recovers the weights (error norm 0.10 measured), keeping the first epoch at the best held-out
    accuracy stops where accuracy saturated (0.38), and a bad select_by is refused."""
    g = torch.Generator().manual_seed(0)
    pairs, steps = 1000, 10
    dim, inputs = reward_feature_dim(5, True), feature_layout(5, True)["compliance"]
    left, right = torch.zeros(pairs, steps, dim), torch.zeros(pairs, steps, dim)
    left[..., inputs] = torch.rand(pairs, steps, 3, generator=g)
    right[..., inputs] = torch.rand(pairs, steps, 3, generator=g)
    offset = 2.0 * torch.randn(pairs, generator=g)
    true_w = torch.tensor([-2.0, -0.5, -1.0])
    prefs = torch.bernoulli(torch.sigmoid(offset + (right[..., inputs] - left[..., inputs]).sum(1) @ true_w), generator=g)
    errors = {}
    for select_by in ("loss", "accuracy"):
        model = RewardModel(k=5, compliance=True, net="linear", zero_output=True, lr=1e-2, members=1,
                            generator=torch.Generator().manual_seed(1))
        model.train(left, right, prefs, epochs=300, patience=30, target_acc=1.0, offset=offset, select_by=select_by,
                    generator=torch.Generator().manual_seed(2))
        errors[select_by] = float(torch.linalg.vector_norm(model.ensemble.members[0][0].weight.detach()[0] - true_w))
    print("weight error by selection:", errors)
    assert errors["loss"] <= 0.15 and errors["accuracy"] >= 0.3
    with pytest.raises(ValueError, match=r"select_by='likelihood': allowed: accuracy, loss"):
        model.train(left, right, prefs, epochs=1, select_by="likelihood")
