"""gymnasium wrapper: env_checker, registration, flat layout, seeding."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from navidiff.envs.gym_wrapper import ENV_ID, CrowdNavGymEnv, register_envs
from navidiff.keys import EVENT_NAMES
from navidiff.sim.config import EnvConfig

TINY = ["env=tiny"]


def _rollout(env: gymnasium.Env, seed: int, steps: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    frames = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(np.append(obs, reward))
        if terminated or truncated:
            obs, _ = env.reset()
            frames.append(obs)
    return frames


# positions are unbounded (humans may leave the area), so the observation Box is infinite on purpose
@pytest.mark.filterwarnings("ignore:.*Box observation space (minimum|maximum) value is")
def test_check_env() -> None:
    env = CrowdNavGymEnv(overrides=TINY)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_make_registered_env() -> None:
    register_envs()
    register_envs()  # idempotent
    assert ENV_ID in gymnasium.registry
    env = gymnasium.make(ENV_ID, overrides=TINY)
    n = 4  # tiny: 3 humans + 1 static obstacle
    assert env.observation_space.shape == (9 + 7 * n,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (9 + 7 * n,) and obs.dtype == np.float32
    assert info["event"] == "running" and info["step_count"] == 0
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert info["event"] in EVENT_NAMES and info["step_count"] == 1 and np.isfinite(info["d_min"])
    env.close()


def test_flat_layout_and_episode_end() -> None:
    env = CrowdNavGymEnv(overrides=TINY)
    obs, _ = env.reset(seed=1)
    n = env.cfg.num_agents
    robot, agents = obs[:9], obs[9 : 9 + 5 * n].reshape(n, 5)
    mask, is_static = obs[9 + 5 * n : 9 + 6 * n], obs[9 + 6 * n :]
    assert np.isclose(np.hypot(*(robot[5:7] - robot[0:2])), 4.0, atol=1e-5)  # on the R = 2 circle
    assert set(np.unique(mask)) <= {0.0, 1.0} and mask.sum() == n and is_static.sum() == 1
    assert np.allclose(agents[is_static == 1, 2:4], 0.0)
    for _ in range(env.cfg.max_steps):  # standing still: the episode ends by the time limit at latest
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
    assert info["event"] in ("collision", "timeout") and truncated == (info["event"] == "timeout")


def test_robot_centric_observation() -> None:
    env = CrowdNavGymEnv(EnvConfig(num_humans=2, time_limit=5.0, circle_radius=3.0), robot_centric=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9 + 9 * 2,) and np.isclose(obs[0], 6.0, atol=1e-5)  # dg of the R = 3 circle


def test_seeding_reproducible() -> None:
    env = CrowdNavGymEnv(overrides=TINY)
    a, b = _rollout(env, 5, 30), _rollout(env, 5, 30)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    c = _rollout(env, 6, 30)
    assert not np.array_equal(a[0], c[0])
    other = CrowdNavGymEnv(overrides=TINY)  # a fresh instance with the same seed agrees too
    assert all(np.array_equal(x, y) for x, y in zip(a, _rollout(other, 5, 30)))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="render_mode='human'"):
        CrowdNavGymEnv(overrides=TINY, render_mode="human")
    with pytest.raises(ValueError, match="env.num_humans=-1"):
        CrowdNavGymEnv(EnvConfig(num_humans=-1))
    env = CrowdNavGymEnv(overrides=TINY)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(2, np.float32))
    assert torch.get_default_dtype() == torch.float32
