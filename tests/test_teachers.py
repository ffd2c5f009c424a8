"""B-Pref scripted teachers and the true social reward ``navidiff-pref-v1``."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from navidiff import keys
from navidiff.rlhf.segments import ABSORBING
from navidiff.rlhf.teachers import (
    TEACHER_REWARD_VERSION,
    TEACHERS,
    SocialRewardConfig,
    Teacher,
    make_teacher,
    preference_terms,
    social_reward,
    uniform_queries,
)

pytestmark = pytest.mark.usefixtures("one_thread")


def pairs_with_diff(diff: torch.Tensor, h: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, H) left / right rewards whose returns differ by ``diff`` (right - left)."""
    left = torch.full((diff.shape[0], h), 0.2)
    right = left.clone()
    right[:, -1] += diff
    return left, right


def test_presets_are_the_six_bpref_teachers() -> None:
    assert list(TEACHERS) == ["oracle", "mistake", "noisy", "skip", "myopic", "equal"]
    assert TEACHERS["oracle"] == Teacher("oracle", beta=-1, gamma=1, eps_mistake=0, eps_skip=0, eps_equal=0)
    assert TEACHERS["mistake"].eps_mistake == 0.1 and TEACHERS["noisy"].beta == 1.0
    assert TEACHERS["skip"].eps_skip == 0.1 and TEACHERS["myopic"].gamma == 0.9 and TEACHERS["equal"].eps_equal == 0.1
    assert TEACHER_REWARD_VERSION == "navidiff-pref-v1"


def test_oracle_label_convention() -> None:
    left = torch.tensor([[0.0, 1.0], [2.0, 2.0], [1.0, 0.0]])
    right = torch.tensor([[1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])  # right better, left better, tie
    pref, skipped = make_teacher("oracle").label(left, right, torch.Generator().manual_seed(0))
    torch.testing.assert_close(pref, torch.tensor([1.0, 0.0, 0.0]))  # ties go left (B-Pref)
    assert not skipped.any()


def test_mistake_rate_is_eps() -> None:
    p = 20_000
    left, right = pairs_with_diff(torch.where(torch.arange(p) % 2 == 0, 1.0, -1.0))
    truth = (torch.arange(p) % 2 == 0).float()
    pref, _ = make_teacher("mistake").label(left, right, torch.Generator().manual_seed(0))
    rate = (pref != truth).float().mean().item()
    assert abs(rate - 0.1) < 4 * math.sqrt(0.1 * 0.9 / p)


def test_noisy_teacher_follows_the_sigmoid() -> None:
    diffs, per = torch.tensor([-2.0, -0.5, 0.0, 0.5, 2.0]), 8_000
    left, right = pairs_with_diff(diffs.repeat_interleave(per))
    pref, _ = make_teacher("noisy").label(left, right, torch.Generator().manual_seed(1))
    freq = pref.reshape(5, per).mean(-1)
    expect = torch.sigmoid(diffs)  # beta = 1
    assert ((freq - expect).abs() < 4 * torch.sqrt(expect * (1 - expect) / per)).all(), (freq, expect)
    beta3 = make_teacher({"name": "noisy", "beta": 3.0})
    freq3 = beta3.label(left, right, torch.Generator().manual_seed(1))[0].reshape(5, per).mean(-1)
    assert abs(freq3[3].item() - torch.sigmoid(torch.tensor(1.5)).item()) < 0.02


def test_equal_rule_gives_one_half() -> None:
    # scale = mean_return_per_step * H = 1 * 5, margin = 0.1 * 5 = 0.5 on the undiscounted returns
    left, right = pairs_with_diff(torch.tensor([0.3, -0.45, 0.6, -2.0]))
    pref, skipped = make_teacher("equal").label(left, right, torch.Generator(), mean_return_per_step=1.0)
    torch.testing.assert_close(pref, torch.tensor([0.5, 0.5, 1.0, 0.0]))
    neg = make_teacher("equal").label(left, right, torch.Generator(), mean_return_per_step=-1.0)[0]
    torch.testing.assert_close(neg, pref)  # |scale|: a margin also for negative mean returns
    assert not skipped.any()
    with pytest.raises(ValueError, match="mean_return_per_step"):
        make_teacher("equal").label(left, right, torch.Generator())


def test_skip_rule() -> None:
    # threshold = 0.1 * 2 * 5 = 1.0 on max(R_left, R_right)
    left = torch.tensor([[0.1] * 5, [0.1] * 5, [0.3] * 5])  # returns 0.5, 0.5, 1.5
    right = torch.tensor([[0.15] * 5, [0.5] * 5, [0.0] * 5])  # returns 0.75, 2.5, 0.0
    pref, skipped = make_teacher("skip").label(left, right, torch.Generator(), mean_return_per_step=2.0)
    assert skipped.tolist() == [True, False, False]
    assert math.isnan(pref[0]) and pref[1:].tolist() == [1.0, 0.0]


def test_myopic_weights_recent_steps_more() -> None:
    left = torch.tensor([[1.0, 0.0, 0.0]])  # return 1.0, discounted 0.9^2 = 0.81
    right = torch.tensor([[0.0, 0.0, 0.85]])  # return 0.85, discounted 0.85
    g = torch.Generator()
    assert make_teacher("oracle").label(left, right, g)[0].item() == 0.0
    assert make_teacher("myopic").label(left, right, g)[0].item() == 1.0
    r_mid = torch.tensor([[0.0, 0.88, 0.0]])  # 0.9 * 0.88 = 0.792 < 0.81
    assert make_teacher("myopic").label(left, r_mid, g)[0].item() == 0.0


def test_make_teacher_errors_and_overrides() -> None:
    allowed = "oracle, mistake, noisy, skip, myopic, equal"
    with pytest.raises(ValueError, match=rf"teacher='sage': unknown; allowed: {allowed}"):
        make_teacher("sage")
    with pytest.raises(ValueError, match="unknown fields \\['temperature'\\]"):
        make_teacher({"name": "noisy", "temperature": 2})
    with pytest.raises(ValueError, match="beta=0"):
        Teacher("bad", beta=0)
    custom = make_teacher({"name": "mine", "gamma": 0.5, "eps_mistake": 0.2})
    assert custom == Teacher("mine", gamma=0.5, eps_mistake=0.2)
    assert make_teacher({"name": "mistake", "eps_mistake": 0.3}).eps_mistake == 0.3


def test_uniform_queries_pairs_distinct_ids() -> None:
    ids = [f"s{i}" for i in range(5)]
    left, right = uniform_queries(ids, 500, torch.Generator().manual_seed(0))
    assert all(a != b for a, b in zip(left, right)) and set(left) == set(right) == set(ids)
    assert (left, right) == uniform_queries(ids, 500, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="at least 2"):
        uniform_queries(["only"], 3, torch.Generator())


def tiny_segment(side: float) -> TensorDict:
    """(1, 2): step 0 real, step 1 absorbing. Robot at the origin moving +x at 0.5 m/s (v_pref 1).

    Agents: a human ahead on the robot's right (1.0, -0.5), a human behind on its right
    (-1.2, -0.3), a static obstacle touching the robot (0.4, 0) and a padded slot.
    """
    robot = torch.tensor([0.0, 0.0, 0.5, 0.0, 0.3, 5.0, 0.0, 1.0, 0.0]).expand(1, 2, 9)
    agents = torch.tensor(
        [[1.0, -0.5, 0, 0, 0.3], [-1.2, -0.3, 0, 0, 0.3], [0.4, 0.0, 0, 0, 0.3], [0.0, 0.0, 0, 0, 0.0]]
    ).expand(1, 2, 4, 5)
    return TensorDict(
        {
            keys.ROBOT_STATE: robot,
            keys.AGENTS: agents,
            keys.AGENT_MASK: torch.tensor([True, True, True, False]).expand(1, 2, 4),
            keys.AGENT_IS_STATIC: torch.tensor([False, False, True, False]).expand(1, 2, 4),
            keys.PREFERENCE: torch.tensor([0.8, side, 1.0]).expand(1, 2, 3),
            keys.ACTION: torch.tensor([[[0.5, 0.0], [0.0, 0.0]]]),
            keys.REWARD: torch.tensor([[0.1, 5.0]]),
            keys.EVENT: torch.zeros(1, 2, dtype=torch.long),
            ABSORBING: torch.tensor([[False, True]]),
        },
        batch_size=[1, 2],
    )


@pytest.mark.parametrize("side,wrong", [(1.0, 1), (-1.0, 0), (0.0, 0)])
def test_social_reward_hand_computed(side: float, wrong: int) -> None:
    gap = math.hypot(1.0, 0.5) - 0.6  # the ahead human; the static obstacle does not count
    dist = 0.8 - gap
    speed = abs(0.5 - 1.0 * 1.0)
    # passing on the right (+1) wants humans on the left: the one ahead on the right is wrong,
    # the one behind is not being passed
    expect = 0.1 - 0.25 * (10.0 * dist + 1.0 * speed + 1.0 * wrong)
    r = social_reward(tiny_segment(side), SocialRewardConfig())
    assert r.shape == (1, 2)
    assert r[0, 0].item() == pytest.approx(expect, abs=1e-6)
    assert r[0, 1].item() == 0.0  # absorbing: 0 although the stored env reward is 5


def test_social_reward_weights_and_radius() -> None:
    seg = tiny_segment(1.0)
    only_side = SocialRewardConfig(w_dist=0.0, w_speed=0.0, w_side=2.0, dt=0.5)
    assert social_reward(seg, only_side)[0, 0].item() == pytest.approx(0.1 - 0.5 * 2.0)
    short = SocialRewardConfig(w_dist=0.0, w_speed=0.0, side_radius=1.0)  # the human is 1.118 m away
    assert social_reward(seg, short)[0, 0].item() == pytest.approx(0.1)
    no_abs = seg.exclude(ABSORBING)
    standing = social_reward(no_abs, SocialRewardConfig(w_dist=0.0))[0, 1].item()
    assert standing == pytest.approx(5.0 - 0.25 * 1.0)  # speed term only: no heading, no side


@pytest.mark.parametrize("side,wrong", [(1.0, 1), (-1.0, 0)])
def test_compliance_inputs_are_the_teachers_terms(side: float, wrong: int) -> None:
    """reward_features(..., compliance=True) ends with the step's [dist, speed / v_pref, side] of
    `preference_terms` (hand values of tiny_segment), 0 on the absorbing step, whatever frame the action is in."""
    from navidiff.rlhf.reward_model import feature_layout, reward_features

    seg = tiny_segment(side)
    args = [seg.get(k) for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC,
                                 keys.PREFERENCE, keys.ACTION)]
    f = reward_features(*args, absorbing=seg.get(ABSORBING), compliance=True)
    got = f[..., feature_layout(5, True)["compliance"]]
    gap = math.hypot(1.0, 0.5) - 0.6
    torch.testing.assert_close(got[0, 0], torch.tensor([0.8 - gap, 0.5, float(wrong)]))
    assert torch.equal(got[0, 1], torch.zeros(3))
    # the goal lies along +x here, so the robot-centric action is the world one: rotate the goal instead
    robot = args[0].clone()
    robot[..., 5:7] = torch.tensor([0.0, 5.0])  # goal straight up: robot frame +x = world +y
    world = args[5]
    robot_frame = torch.stack([world[..., 1], -world[..., 0]], dim=-1)
    a = reward_features(robot, *args[1:5], world, compliance=True)
    b = reward_features(robot, *args[1:5], robot_frame, action_frame="robot", compliance=True)
    torch.testing.assert_close(a, b)
    dist, speed, n_wrong = preference_terms(args[0], args[1], args[2] & ~args[3], args[4], world)
    torch.testing.assert_close(a[..., -3:], torch.stack([dist, speed, n_wrong.float()], -1))
