"""`CrowdNavEnv`: the batched crowd simulator as a TorchRL environment.

Observation (world frame, all batch first):

- ``robot_state`` (B, 9): ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``;
- ``agents`` (B, N, 5): ``[px, py, vx, vy, radius]`` of humans and static obstacles (padded
  agents are all zero);
- ``agent_mask``, ``agent_is_static`` (B, N) bool;
- ``preference`` (B, 3): ``[social_distance, passing_side, speed_fraction]``, drawn per episode
  from ``cfg.preference`` (the human-preference part of the condition I_C);
- ``event`` (B,) int64 (``keys.EVENT_*``), ``d_min`` (B,) swept robot-agent boundary distance of
  the last step (after a reset: the distance of the fresh scene), ``step_count`` (B,) int64.

Action ``(B, 2)``: ``(vx, vy)`` in ``[-v_pref, v_pref]^2`` (holonomic; norm-clipped to the
``v_pref`` disc), or ``(v, omega)`` (unicycle). Reward ``(B, 1)``; ``done = terminated | truncated``
with ``terminated`` on success or collision and ``truncated`` at the time limit.
"""
from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from navidiff import keys
from navidiff.sim.config import EnvConfig
from navidiff.sim.core import CrowdSim
from navidiff.sim.kinematics import action_bounds

ROBOT_STATE_DIM = 9
AGENT_DIM = 5
PREFERENCE_DIM = 3  # social_distance (m), passing_side (-1 / 0 / +1), speed_fraction
PREFERENCE_SEED_SALT = 0x5EED_F00D  # the preference generator is seeded with (env seed XOR this)


class CrowdNavEnv(EnvBase):
    """Crowd navigation for ``B`` envs stepped together.

    Args:
        cfg: environment configuration (validated here).
        batch_size: number of envs ``B`` (an int, or a one-element sequence).
        device: device of the simulator and of every output tensor.
        dtype: floating dtype of observations, actions and rewards.
        seed: seed of the env's private ``torch.Generator``; ``None`` seeds it from OS entropy.

    in_keys: ``action`` (B, 2) -> out_keys: the observation keys above, ``reward`` (B, 1),
    ``done`` / ``terminated`` / ``truncated`` (B, 1). ``_reset`` honours the ``"_reset"`` (B, 1)
    mask: only flagged envs get new scenes.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
    ) -> None:
        if not isinstance(batch_size, int):
            if len(batch_size) != 1:
                raise ValueError(f"batch_size={tuple(batch_size)}: expected an int or a one-element sequence")
            batch_size = int(batch_size[0])
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: expected a positive int")
        cfg.validate()
        device = torch.device(device)
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.cfg = cfg
        self.float_dtype = dtype
        self.sim = CrowdSim(cfg, batch_size, device=device, dtype=dtype)
        self._gen = torch.Generator(device=device)
        self._pref_gen = torch.Generator(device=device)  # preferences: own stream, scenes stay those of the seed
        self._preference = self._fixed_preference(batch_size)
        self._make_specs()
        self._set_seed(seed)

    def _make_specs(self) -> None:
        b, n, dev, f = self.batch_size, self.cfg.num_agents, self.device, self.float_dtype
        observation = Composite(
            {
                keys.ROBOT_STATE: Unbounded(shape=(ROBOT_STATE_DIM,), device=dev, dtype=f),
                keys.AGENTS: Unbounded(shape=(n, AGENT_DIM), device=dev, dtype=f),
                keys.AGENT_MASK: Categorical(2, shape=(n,), device=dev, dtype=torch.bool),
                keys.AGENT_IS_STATIC: Categorical(2, shape=(n,), device=dev, dtype=torch.bool),
                keys.PREFERENCE: Unbounded(shape=(PREFERENCE_DIM,), device=dev, dtype=f),
                keys.EVENT: Categorical(len(keys.EVENT_NAMES), shape=(), device=dev, dtype=torch.int64),
                keys.D_MIN: Unbounded(shape=(), device=dev, dtype=f),
                keys.STEP_COUNT: Unbounded(shape=(), device=dev, dtype=torch.int64),
            },
            shape=(),
            device=dev,
        )
        low, high = action_bounds(self.cfg.robot)
        action = Composite(
            {
                keys.ACTION: Bounded(
                    low=torch.tensor(low, dtype=f, device=dev),
                    high=torch.tensor(high, dtype=f, device=dev),
                    shape=(2,),
                    device=dev,
                    dtype=f,
                )
            },
            shape=(),
            device=dev,
        )
        reward = Composite({keys.REWARD: Unbounded(shape=(1,), device=dev, dtype=f)}, shape=(), device=dev)
        flag = lambda: Categorical(2, shape=(1,), device=dev, dtype=torch.bool)  # noqa: E731
        done = Composite(
            {keys.DONE: flag(), keys.TERMINATED: flag(), keys.TRUNCATED: flag()}, shape=(), device=dev
        )
        self.full_observation_spec = observation.expand(b)
        self.full_action_spec = action.expand(b)
        self.full_reward_spec = reward.expand(b)
        self.full_done_spec = done.expand(b)

    # --- EnvBase hooks ---------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._gen.seed()
        else:
            self._gen.manual_seed(int(seed))
        self._pref_gen.manual_seed(int(self._gen.initial_seed()) ^ PREFERENCE_SEED_SALT)

    def get_rng_state(self) -> dict[str, Tensor]:
        """States of the scene and preference generators (checkpoints)."""
        return {"scene": self._gen.get_state(), "preference": self._pref_gen.get_state()}

    def set_rng_state(self, state: dict[str, Tensor] | Tensor) -> None:
        """Restores `get_rng_state` (a bare tensor is the scene generator's state of older checkpoints)."""
        if isinstance(state, Tensor):
            self._gen.set_state(state)
            return
        self._gen.set_state(state["scene"])
        self._pref_gen.set_state(state["preference"])

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        mask = tensordict.get(keys.RESET, None) if tensordict is not None else None
        self.sim.reset(self._gen, mask)
        self._draw_preference(mask)
        b = self.batch_size[0]
        no = torch.zeros(b, 1, dtype=torch.bool, device=self.device)
        event = torch.full((b,), keys.EVENT_RUNNING, dtype=torch.long, device=self.device)
        out = self._observation(event, self.sim.distance_now())
        out[keys.DONE] = no
        out[keys.TERMINATED] = no.clone()
        out[keys.TRUNCATED] = no.clone()
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        res = self.sim.step(tensordict.get(keys.ACTION), self._gen)
        out = self._observation(res.event, res.d_min)
        terminated = res.terminated.unsqueeze(-1)
        truncated = res.truncated.unsqueeze(-1)
        out[keys.REWARD] = res.reward.unsqueeze(-1)
        out[keys.DONE] = terminated | truncated
        out[keys.TERMINATED] = terminated
        out[keys.TRUNCATED] = truncated
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _fixed_preference(self, b: int) -> Tensor:
        pr = self.cfg.preference
        lo = [pr.social_distance_range[0], float(pr.sides[0]), pr.speed_fraction_range[0]]
        return torch.tensor(lo, dtype=self.float_dtype, device=self.device).expand(b, PREFERENCE_DIM).clone()

    def _draw_preference(self, mask: Tensor | None) -> None:
        """New preferences for the reset envs, from their own generator (the scenes do not depend on them)."""
        pr = self.cfg.preference
        if not pr.random:
            return
        b, dev, f, g = self.batch_size[0], self.device, self.float_dtype, self._pref_gen
        u = torch.rand(b, 2, generator=g, device=dev, dtype=f)
        sd_lo, sd_hi = pr.social_distance_range
        sp_lo, sp_hi = pr.speed_fraction_range
        sides = torch.tensor([float(v) for v in pr.sides], dtype=f, device=dev)
        side = sides[torch.randint(len(sides), (b,), generator=g, device=dev)]
        new = torch.stack([sd_lo + (sd_hi - sd_lo) * u[:, 0], side, sp_lo + (sp_hi - sp_lo) * u[:, 1]], dim=-1)
        sel = torch.ones(b, dtype=torch.bool, device=dev) if mask is None else mask.reshape(b).bool()
        self._preference = torch.where(sel.unsqueeze(-1), new, self._preference)

    def _observation(self, event: Tensor, d_min: Tensor) -> dict[str, Tensor]:
        s = self.sim.state
        robot = torch.cat(
            (
                s.robot_pos,
                s.robot_vel,
                s.robot_radius.unsqueeze(-1),
                s.robot_goal,
                s.robot_v_pref.unsqueeze(-1),
                s.robot_theta.unsqueeze(-1),
            ),
            dim=-1,
        )
        agents = torch.cat((s.pos, s.vel, s.radius.unsqueeze(-1)), dim=-1)
        agents = torch.where(s.mask.unsqueeze(-1), agents, 0.0)
        return {
            keys.ROBOT_STATE: robot,
            keys.AGENTS: agents,
            # Copies: torchrl's partial reset writes into the returned tensors in place.
            keys.AGENT_MASK: s.mask.clone(),
            keys.AGENT_IS_STATIC: s.is_static.clone(),
            keys.PREFERENCE: self._preference.clone(),
            keys.EVENT: event,
            keys.D_MIN: d_min,
            keys.STEP_COUNT: s.step_count,
        }
