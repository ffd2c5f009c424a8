"""`rollout_events` on the tiny env with the straight-line robot: shapes, masks and consistency."""
from __future__ import annotations

import json

import pytest
import torch
from torch import Tensor

from navidiff import keys
from navidiff.envs import make_env, make_env_config
from navidiff.envs.crowdnav import CrowdNavEnv
from navidiff.eval.metrics import summarize
from navidiff.eval.rollout import rollout_events
from navidiff.policies import make_linear_policy

B = 8


def tiny_env() -> CrowdNavEnv:
    """The tiny test env, 8 episodes, seed 3, without transforms."""
    return make_env(make_env_config(["env=tiny", "batch_size=8", "seed=3"]), transforms=False)


@pytest.fixture(scope="module")
def record() -> dict[str, Tensor | float]:
    env = tiny_env()
    return rollout_events(env, make_linear_policy(env.cfg.time_step))


def test_shapes(record: dict[str, Tensor | float]) -> None:
    t = record["robot"].shape[1] - 1
    n = record["agent_mask"].shape[-1]
    assert record["agents"].shape == (B, t + 1, n, 2)
    assert record["robot_vel"].shape == (B, t, 2)
    for name in ("d_min_t", "reward", "alive"):
        assert record[name].shape == (B, t), name
    assert record["alive"].dtype == torch.bool
    assert record["agent_mask_t"].shape == (B, t + 1, n)
    assert record["start"].shape == record["goal"].shape == (B, 2)
    assert record["v_pref"].shape == record["robot_radius"].shape == (B,)
    assert record["dt"] == 0.25
    # The loop stops once every episode has ended.
    assert (record["event"] != keys.EVENT_RUNNING).all()
    assert t == int(record["steps"].max())


def test_alive_ends_at_steps(record: dict[str, Tensor | float]) -> None:
    alive, steps = record["alive"], record["steps"]
    t = torch.arange(alive.shape[1])
    assert torch.equal(alive, t < steps.unsqueeze(-1))
    # Padding after the event.
    assert (record["robot_vel"][~alive] == 0).all()
    assert (record["reward"][~alive] == 0).all()
    assert torch.isnan(record["d_min_t"][~alive]).all()
    torch.testing.assert_close(record["d_min"], torch.where(alive, record["d_min_t"], torch.inf).amin(-1))


def test_positions_integrate_velocities(record: dict[str, Tensor | float]) -> None:
    robot, vel, dt = record["robot"], record["robot_vel"], record["dt"]
    torch.testing.assert_close(robot[:, 0], record["start"])
    want = record["start"].unsqueeze(1) + torch.cumsum(vel * dt, 1)
    torch.testing.assert_close(robot[:, 1:], want, atol=1e-5, rtol=0)
    # Straight-line robot at its preferred speed (or less on the last step).
    speed = torch.linalg.vector_norm(vel, dim=-1)
    assert (speed <= record["v_pref"].unsqueeze(-1) + 1e-5).all()


def test_events_match_done_flags(record: dict[str, Tensor | float]) -> None:
    # Re-run the same seeded env by hand, never resetting, and read its done / event flags.
    env = tiny_env()
    policy = make_linear_policy(env.cfg.time_step)
    td = env.reset()
    done, event, reward = [], [], []
    for _ in range(env.cfg.max_steps):
        nxt = env.step(policy(td))[keys.NEXT]
        done.append(nxt[keys.DONE].reshape(B))
        event.append(nxt[keys.EVENT])
        reward.append(nxt[keys.REWARD].reshape(B))
        td = nxt
    done, event, reward = torch.stack(done, 1), torch.stack(event, 1), torch.stack(reward, 1)
    first = done.int().argmax(1)  # every tiny episode ends within the time limit
    assert done.any(1).all()
    assert torch.equal(record["steps"], first + 1)
    first_event = event.gather(1, first.unsqueeze(1)).squeeze(1)
    assert torch.equal(record["event"], first_event)
    for code in (keys.EVENT_SUCCESS, keys.EVENT_COLLISION, keys.EVENT_TIMEOUT):
        assert int((record["event"] == code).sum()) == int((first_event == code).sum())
    alive = record["alive"]
    torch.testing.assert_close(record["reward"][alive], reward[:, : alive.shape[1]][alive])
    # Success means the last recorded position is inside the goal disc.
    last = record["robot"].gather(1, record["steps"].view(B, 1, 1).expand(B, 1, 2)).squeeze(1)
    inside = torch.linalg.vector_norm(last - record["goal"], dim=-1) < record["robot_radius"]
    assert torch.equal(inside, record["event"] == keys.EVENT_SUCCESS)


def test_agent_mask_t_and_summary(record: dict[str, Tensor | float]) -> None:
    mask_t = record["agent_mask_t"]
    assert torch.equal(mask_t, record["agent_mask"].unsqueeze(1).expand_as(mask_t))  # simulated scenes
    s = summarize(record, bootstrap=100)
    json.dumps(s, allow_nan=False)
    assert s["episodes"] == B and s["successes"] + s["collisions"] + s["timeouts"] == B
    assert s["steps"] == int(record["steps"].sum())


def test_on_step_reports_ended_episodes(record: dict[str, Tensor | float]) -> None:
    env = tiny_env()
    seen: list[int] = []
    rec = rollout_events(env, make_linear_policy(env.cfg.time_step), on_step=seen.append)
    t = rec["alive"].shape[1]
    want = [int((rec["steps"] <= k).sum()) for k in range(1, t + 1)]
    assert seen == want and seen[-1] == B
    assert torch.equal(rec["event"], record["event"])  # same seed, same episodes


def test_max_steps_cap() -> None:
    env = tiny_env()
    rec = rollout_events(env, make_linear_policy(env.cfg.time_step), max_steps=3)
    assert rec["robot"].shape[1] == 4 and rec["alive"].shape == (B, 3)
    running = rec["event"] == keys.EVENT_RUNNING
    assert running.any()
    assert (rec["steps"][running] == 3).all() and rec["alive"][running].all()
