"""Episodes and segments: boundaries of a real rollout, absorbing padding, skipped open episodes, seeding."""
from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict, TensorDictBase

from navidiff import keys
from navidiff.envs import CrowdNavEnv
from navidiff.rlhf.segments import ABSORBING, SEGMENT_KEYS, episodes_from_rollout, sample_segments
from navidiff.sim.config import EnvConfig

pytestmark = pytest.mark.usefixtures("one_thread")


def tiny() -> EnvConfig:
    """3 humans + 1 static obstacle on a 2 m circle, 20-step episodes (as tests/test_env.py)."""
    return dataclasses.replace(
        EnvConfig(), time_limit=5.0, num_humans=3, num_static=1, circle_radius=2.0, square_width=4.0,
        goal_change_interval=1.0,
    )


def chase_or_goal(td: TensorDictBase) -> TensorDictBase:
    """Env 0 runs at the nearest agent (short collision episodes), env 1 walks to its goal."""
    rs, ag = td[keys.ROBOT_STATE], td[keys.AGENTS]
    rel = ag[..., 0:2] - rs[..., None, 0:2]
    near = torch.linalg.vector_norm(rel, dim=-1).masked_fill(~td[keys.AGENT_MASK], 1e9).argmin(-1)
    chase = rel[torch.arange(rel.shape[0]), near]
    goal = rs[..., 5:7] - rs[..., 0:2]
    a = torch.stack([chase[0], goal[1]])
    td[keys.ACTION] = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True).clamp_min(1e-6)
    return td


def synthetic_rollout() -> TensorDict:
    """(2, 8) rollout: env 0 collides at t = 2 then runs 5 open steps; env 1 runs 8 open steps.

    The robot's px before step t of env b is 100 b + t, after it 100 b + t + 0.5; the executed
    velocity of the step is (t + 1, b + 1) and its reward 10 b + t + 1.
    """
    b, t, n = 2, 8, 2
    time = torch.arange(t, dtype=torch.float32).expand(b, t)
    env = torch.arange(b, dtype=torch.float32).unsqueeze(1).expand(b, t)
    robot = torch.zeros(b, t, 9)
    robot[..., 0] = 100 * env + time
    nxt_robot = robot.clone()
    nxt_robot[..., 0] += 0.5
    nxt_robot[..., 2], nxt_robot[..., 3] = time + 1, env + 1
    agents = torch.randn(b, t, n, 5, generator=torch.Generator().manual_seed(0))
    done = torch.zeros(b, t, 1, dtype=torch.bool)
    done[0, 2] = True
    event = torch.zeros(b, t, dtype=torch.long)
    event[0, 2] = keys.EVENT_COLLISION
    obs = lambda r, a: {  # noqa: E731
        keys.ROBOT_STATE: r, keys.AGENTS: a, keys.AGENT_MASK: torch.ones(b, t, n, dtype=torch.bool),
        keys.AGENT_IS_STATIC: torch.zeros(b, t, n, dtype=torch.bool), keys.PREFERENCE: torch.ones(b, t, 3),
    }
    nxt = {**obs(nxt_robot, agents + 1), keys.REWARD: (10 * env + time + 1).unsqueeze(-1), keys.DONE: done,
           keys.EVENT: event}
    return TensorDict({**obs(robot, agents), keys.NEXT: nxt}, batch_size=[b, t])


def test_episode_boundaries_of_env_rollout() -> None:
    env = CrowdNavEnv(tiny(), batch_size=2, seed=0)
    td = env.rollout(45, chase_or_goal, break_when_any_done=False)
    ep = episodes_from_rollout(td)
    done = td["next", keys.DONE].squeeze(-1)
    last = done.clone()
    last[:, -1] = True
    assert len(ep) == int(last.sum())
    # The rollout starts at a reset, so every episode's length is the env's step count at its end.
    torch.testing.assert_close(ep.length, td["next", keys.STEP_COUNT][last])
    torch.testing.assert_close(ep.ended, done[last])
    torch.testing.assert_close(ep.env, torch.arange(2).unsqueeze(1).expand(2, 45)[last])
    torch.testing.assert_close(ep.final[keys.ROBOT_STATE], td["next", keys.ROBOT_STATE][last])
    torch.testing.assert_close(ep.final[keys.EVENT], td["next", keys.EVENT][last])
    for b in range(2):  # the episodes of an env, laid end to end, are its rollout row
        rows = [ep.steps[i, : ep.length[i]] for i in range(len(ep)) if ep.env[i] == b]
        cat = torch.cat(rows)
        torch.testing.assert_close(cat[keys.ROBOT_STATE], td[b][keys.ROBOT_STATE])
        torch.testing.assert_close(cat[keys.ACTION], td[b]["next", keys.ROBOT_STATE][:, 2:4])
        torch.testing.assert_close(cat[keys.REWARD], td[b]["next", keys.REWARD].squeeze(-1))
        torch.testing.assert_close(cat[keys.EVENT], td[b]["next", keys.EVENT])
    collisions = ep.ended & (ep.final[keys.EVENT] == keys.EVENT_COLLISION) & (ep.length < 10)
    assert collisions.any(), "the chasing env should collide within 10 steps at least once"

    seg = sample_segments(ep, 10, 64, torch.Generator().manual_seed(0))
    assert set(seg.keys()) == set(SEGMENT_KEYS) and seg.batch_size == (64, 10)
    pad = seg[ABSORBING]
    assert pad.any() and not pad[:, 0].any()
    assert (seg[keys.REWARD][pad] == 0).all() and (seg[keys.ACTION][pad] == 0).all()
    assert (pad[:, :-1] <= pad[:, 1:]).all(), "absorbing steps only trail the real ones"


def test_short_collision_episode_is_padded_with_absorbing_steps() -> None:
    ep = episodes_from_rollout(synthetic_rollout())
    torch.testing.assert_close(ep.length, torch.tensor([3, 5, 8]))
    torch.testing.assert_close(ep.ended, torch.tensor([True, False, False]))
    seg = sample_segments(ep, 6, 200, torch.Generator().manual_seed(1))
    crash = seg[seg[keys.ROBOT_STATE][:, 0, 0] < 50]  # env 0: only its 3-step collision episode
    assert crash.batch_size[0] > 0
    expect_abs = torch.tensor([False] * 3 + [True] * 3)
    assert (crash[ABSORBING] == expect_abs).all()
    px = crash[keys.ROBOT_STATE][..., 0]
    torch.testing.assert_close(px[:, :3], torch.tensor([0.0, 1.0, 2.0]).expand(px.shape[0], 3))
    torch.testing.assert_close(px[:, 3:], torch.full((px.shape[0], 3), 2.5))  # the state after the crash
    after_crash = synthetic_rollout()["next", keys.AGENTS][0, 2]
    torch.testing.assert_close(crash[keys.AGENTS][:, 3:], after_crash.expand(px.shape[0], 3, -1, -1))
    torch.testing.assert_close(crash[keys.REWARD], torch.tensor([1.0, 2.0, 3.0, 0, 0, 0]).expand(px.shape[0], 6))
    torch.testing.assert_close(crash[keys.ACTION][:, 3:], torch.zeros(px.shape[0], 3, 2))
    torch.testing.assert_close(crash[keys.ACTION][:, :3, 0], torch.tensor([1.0, 2.0, 3.0]).expand(px.shape[0], 3))
    assert (crash[keys.EVENT][:, 2:] == keys.EVENT_COLLISION).all() and (crash[keys.EVENT][:, :2] == 0).all()


def test_open_short_episodes_are_skipped() -> None:
    seg = sample_segments(episodes_from_rollout(synthetic_rollout()), 6, 300, torch.Generator().manual_seed(2))
    px0 = seg[keys.ROBOT_STATE][:, 0, 0]
    from_env0 = px0 < 50
    assert (px0[from_env0] == 0).all(), "env 0's 5-step open episode (px 3..7) must never be drawn"
    long_open = seg[~from_env0]
    assert not long_open[ABSORBING].any()
    starts = (long_open[keys.ROBOT_STATE][:, 0, 0] - 100).long()
    assert set(starts.tolist()) == {0, 1, 2}  # uniform over the starts with 6 real steps left
    with pytest.raises(ValueError, match="no episode ended or has 9 steps"):
        sample_segments(episodes_from_rollout(synthetic_rollout()[1:]), 9, 4, torch.Generator())


def test_max_tail_pad_lets_starts_run_past_the_end() -> None:
    ep = episodes_from_rollout(synthetic_rollout())
    seg = sample_segments(ep, 2, 400, torch.Generator().manual_seed(3), max_tail_pad=1)
    px0 = seg[keys.ROBOT_STATE][:, 0, 0]
    crash = seg[px0 < 3]  # env 0's collision episode covers px 0, 1, 2
    starts = crash[keys.ROBOT_STATE][:, 0, 0].long()
    assert set(starts.tolist()) == {0, 1, 2}  # 2 = the last step + one absorbing step
    assert (crash[ABSORBING][:, 1] == (starts == 2)).all()
    opened = seg[px0 >= 3]  # open episodes (px 3..7 and 100..107) keep 2 real steps
    assert not opened[ABSORBING].any()
    assert set(opened[keys.ROBOT_STATE][:, 0, 0].long().tolist()) == {3, 4, 5, 6, *range(100, 107)}


def test_sampling_is_deterministic_given_the_generator() -> None:
    ep = episodes_from_rollout(synthetic_rollout())
    a = sample_segments(ep, 6, 32, torch.Generator().manual_seed(7))
    b = sample_segments(ep, 6, 32, torch.Generator().manual_seed(7))
    c = sample_segments(ep, 6, 32, torch.Generator().manual_seed(8))
    assert (a == b).all()
    assert not torch.equal(a[keys.ROBOT_STATE], c[keys.ROBOT_STATE])


def test_single_env_and_time_first_layouts() -> None:
    td = synthetic_rollout()
    one = episodes_from_rollout(td[0])
    torch.testing.assert_close(one.length, torch.tensor([3, 5]))
    time_first = td.transpose(0, 1).refine_names("time", None)
    ep, ref = episodes_from_rollout(time_first), episodes_from_rollout(td)
    torch.testing.assert_close(ep.length, ref.length)
    assert (ep.steps == ref.steps).all()


@pytest.mark.parametrize("pad, rate", [(0, 1 / 2), (1, 2 / 3)])
def test_tail_padding_shows_the_episode_end_at_the_stated_rate(pad, rate) -> None:
    """An ended episode of L steps, segments of H: with ``max_tail_pad = p`` the start is uniform over
    L - H + 1 + p values and the end (its event) is in view for 1 + p of them: (1 + p) / (L - H + 1 + p).
    Env 0's collision episode: L = 3, H = 2 -> 1/2 without padding, 2/3 with p = H - 1 = 1."""
    ep = episodes_from_rollout(synthetic_rollout())
    seg = sample_segments(ep, 2, 6000, torch.Generator().manual_seed(0), max_tail_pad=pad)
    crash = seg[seg[keys.ROBOT_STATE][:, 0, 0] < 3]
    shows_end = (crash[keys.EVENT] == keys.EVENT_COLLISION).any(-1).double().mean().item()
    assert abs(shows_end - rate) < 0.04 and crash.shape[0] > 500
