"""Single-env gymnasium view of `CrowdNavEnv` (B = 1), registered as ``navidiff/CrowdNav-v0``.

Flat observation (float32), N = num_humans + num_static agent slots:

* world frame (default): ``[robot_state (9), agents (N x 5, row-major), mask (N), is_static (N)]``,
  i.e. ``ROBOT_STATE``, ``AGENTS``, ``AGENT_MASK``, ``AGENT_IS_STATIC``, size ``9 + 7 N``;
* ``robot_centric=True``: ``[robot_rc (9), agents_rc (N x 7), mask (N), is_static (N)]``, size
  ``9 + 9 N`` (layout of `RobotCentricTransform`).

Masks are 0.0 / 1.0. The action is a Box(2,) taken from the env's action spec.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv

from navidiff.envs.transforms import RobotCentricTransform
from navidiff.keys import (
    ACTION,
    AGENT_IS_STATIC,
    AGENT_MASK,
    AGENTS,
    AGENTS_RC,
    D_MIN,
    EVENT,
    EVENT_NAMES,
    EVENT_SUCCESS,
    REWARD,
    ROBOT_RC,
    ROBOT_STATE,
    STEP_COUNT,
    TERMINATED,
    TRUNCATED,
)
from navidiff.sim.config import EnvConfig

ENV_ID = "navidiff/CrowdNav-v0"


def _action_bounds(env: Any, cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of one env's action, from a bounded action spec, else from the config."""
    spec = env.action_spec
    low, high = getattr(spec, "low", None), getattr(spec, "high", None)
    if low is not None and high is not None:
        return (low.reshape(-1, 2)[0].cpu().numpy().astype(np.float32),
                high.reshape(-1, 2)[0].cpu().numpy().astype(np.float32))
    v, w = cfg.robot.v_pref, cfg.robot.max_angular_speed
    if cfg.robot.kinematics == "unicycle":
        return np.array([0.0, -w], np.float32), np.array([v, w], np.float32)
    return np.array([-v, -v], np.float32), np.array([v, v], np.float32)


class CrowdNavGymEnv(gymnasium.Env):
    """gymnasium.Env over one `CrowdNavEnv`: flat Box observation, Box(2,) action.

    Args:
        cfg: `EnvConfig`, an env mapping / DictConfig (``env`` node or root), or None.
        overrides: Hydra overrides composed from conf/ when ``cfg`` is None, e.g. ``["env=tiny"]``;
            with neither, the `EnvConfig` defaults (the navistar setting) are used.
        robot_centric: observe the robot-centric frame instead of the world frame.
        device: torch device of the simulator.
        render_mode: only None is supported.

    ``info`` carries ``event`` (one of ``EVENT_NAMES``), ``d_min`` (m), ``step_count`` and
    ``is_success``.
    """

    metadata = {"render_modes": [], "render_fps": 4}

    def __init__(
        self,
        cfg: EnvConfig | Mapping[str, Any] | None = None,
        overrides: Sequence[str] | None = None,
        robot_centric: bool = False,
        device: str | torch.device = "cpu",
        render_mode: str | None = None,
    ) -> None:
        from navidiff.envs.crowdnav import CrowdNavEnv
        from navidiff.envs.factory import make_env_config, to_env_config

        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: unsupported; allowed: None")
        if cfg is None:
            cfg = make_env_config(list(overrides)) if overrides is not None else EnvConfig()
        self.cfg = to_env_config(cfg)
        self.render_mode = render_mode
        self.robot_centric = robot_centric
        self._device = torch.device(device)
        base = CrowdNavEnv(self.cfg, batch_size=1, device=self._device, dtype=torch.float32)
        self._env = TransformedEnv(base, RobotCentricTransform(
            use_heading=self.cfg.robot.kinematics == "unicycle")) if robot_centric else base
        self._keys = (ROBOT_RC, AGENTS_RC) if robot_centric else (ROBOT_STATE, AGENTS)
        n = self.cfg.num_agents
        size = 9 + (9 if robot_centric else 7) * n
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(size,), dtype=np.float32)
        low, high = _action_bounds(base, self.cfg)
        self.action_space = spaces.Box(low, high, dtype=np.float32)
        self._td: TensorDictBase | None = None

    def _flat_obs(self, td: TensorDictBase) -> np.ndarray:
        """(1, ...) observation entries -> flat float32 vector (module docstring)."""
        parts = [
            td.get(self._keys[0])[0].reshape(-1).float(),
            td.get(self._keys[1])[0].reshape(-1).float(),
            td.get(AGENT_MASK)[0].reshape(-1).float(),
            td.get(AGENT_IS_STATIC)[0].reshape(-1).float(),
        ]
        return torch.cat(parts).cpu().numpy()

    @staticmethod
    def _info(td: TensorDictBase) -> dict[str, Any]:
        event = int(td.get(EVENT).reshape(-1)[0])
        return {
            "event": EVENT_NAMES[event],
            "d_min": float(td.get(D_MIN).reshape(-1)[0]),
            "step_count": int(td.get(STEP_COUNT).reshape(-1)[0]),
            "is_success": event == EVENT_SUCCESS,
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode; ``seed`` restarts the episode stream at that seed (navidiff.sim.rng). ``options`` is unused."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.set_seed(int(seed))
        self._td = self._env.reset()
        return self._flat_obs(self._td), self._info(self._td)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control step with ``action`` of shape (2,)."""
        if self._td is None:
            raise RuntimeError("CrowdNavGymEnv.step called before reset()")
        a = torch.as_tensor(np.asarray(action, dtype=np.float32), device=self._device).reshape(1, 2)
        td = self._td.clone(False).set(ACTION, a)
        nxt = self._env.step(td).get("next")
        self._td = nxt
        terminated = bool(nxt.get(TERMINATED).reshape(-1)[0])
        truncated = bool(nxt.get(TRUNCATED).reshape(-1)[0])
        reward = float(nxt.get(REWARD).reshape(-1)[0])
        return self._flat_obs(nxt), reward, terminated, truncated, self._info(nxt)

    def close(self) -> None:
        if not self._env.is_closed:
            self._env.close()


def register_envs() -> None:
    """Registers ``navidiff/CrowdNav-v0`` with gymnasium; calling it again is a no-op."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="navidiff.envs.gym_wrapper:CrowdNavGymEnv")
