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

import os
import warnings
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
from navidiff.sim.rng import TAG, episode_keys, seed_key, uniform

ROBOT_STATE_DIM = 9
AGENT_DIM = 5
PREFERENCE_DIM = 3  # social_distance (m), passing_side (-1 / 0 / +1), speed_fraction


class CrowdNavEnv(EnvBase):
    """Crowd navigation for ``B`` envs stepped together.

    Args:
        cfg: environment configuration (validated here).
        batch_size: number of envs ``B`` (an int, or a one-element sequence).
        device: device of the simulator and of every output tensor.
        dtype: floating dtype of observations, actions and rewards.
        seed: seed of the episode streams; ``None`` draws one from OS entropy.
        first_slot: env b runs the episodes of stream (slot) ``first_slot + b``.

    Episodes are reproducible from (seed, slot, episode index) alone (`navidiff.sim.rng`): env b's j-th
    episode (scene, preference draw, every human goal change) is the same whatever the batch size, the
    other envs or the order of their resets. Evaluation runs episode i as slot i's first episode, so any
    batch split of the episodes gives the same ones.

    in_keys: ``action`` (B, 2) -> out_keys: the observation keys above, ``reward`` (B, 1),
    ``done`` / ``terminated`` / ``truncated`` (B, 1). ``_reset`` honours the ``"_reset"`` (B, 1)
    mask: only flagged envs get new scenes (their slots' next episodes).
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int | Sequence[int] = 1,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        first_slot: int = 0,
    ) -> None:
        if not isinstance(batch_size, int):
            if len(batch_size) != 1:
                raise ValueError(f"batch_size={tuple(batch_size)}: expected an int or a one-element sequence")
            batch_size = int(batch_size[0])
        if batch_size < 1:
            raise ValueError(f"batch_size={batch_size}: expected a positive int")
        if isinstance(first_slot, bool) or not isinstance(first_slot, int) or first_slot < 0:
            raise ValueError(f"first_slot={first_slot!r}: expected an integer >= 0")
        cfg.validate()
        device = torch.device(device)
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.cfg = cfg
        self.float_dtype = dtype
        self.sim = CrowdSim(cfg, batch_size, device=device, dtype=dtype)
        self._slot = first_slot + torch.arange(batch_size, dtype=torch.int64, device=device)  # each env's stream
        self._episode = torch.zeros(batch_size, dtype=torch.int64, device=device)  # episodes each slot has begun
        self._key = torch.zeros(batch_size, dtype=torch.int64, device=device)  # the running episode's key
        self._started = False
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
        """A new seed: every slot's stream starts again at episode 0."""
        if seed is None:
            seed = int.from_bytes(os.urandom(8), "little") >> 1
        self.episode_seed = int(seed)
        self._seed_key = seed_key(self.episode_seed, self.device)
        self._episode.zero_()

    @property
    def episode_index(self) -> Tensor:
        """(B,) int64: the index of the episode each env runs within its slot's stream (-1 before a reset)."""
        return self._episode - 1

    def get_rng_state(self) -> dict[str, Tensor]:
        """What continues the episode streams (checkpoints): the seed key, each slot's episode counter and key."""
        return {"seed_key": self._seed_key.clone(), "episode": self._episode.clone(), "key": self._key.clone()}

    def set_rng_state(self, state: dict[str, Tensor] | Tensor) -> None:
        """Restores `get_rng_state`. A checkpoint of the generator-based streams (before 2026-12-20) cannot
        continue them: a warning says so and the slots go on from their current episode counters."""
        if not isinstance(state, dict) or "episode" not in state:
            warnings.warn("env RNG state from before per-episode scene keys (navidiff < 2026-12-20): the run "
                          "resumes with fresh episode streams, the scenes differ from the killed run's",
                          RuntimeWarning, stacklevel=2)
            return
        if state["episode"].shape != self._episode.shape:
            raise ValueError(f"env RNG state holds {state['episode'].shape[0]} slots, this env has "
                             f"{self._episode.shape[0]} (algo.num_envs must match to resume)")
        self._seed_key = state["seed_key"].to(self.device)
        self._episode = state["episode"].to(self.device).clone()
        self._key = state["key"].to(self.device).clone()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        mask = tensordict.get(keys.RESET, None) if tensordict is not None else None
        b = self.batch_size[0]
        if mask is None or not self._started:
            sel, mask = torch.ones(b, dtype=torch.bool, device=self.device), None
        else:
            sel = mask.reshape(b).to(device=self.device, dtype=torch.bool)
        key = episode_keys(self._seed_key, self._slot[sel], self._episode[sel])
        self._key[sel] = key
        self._episode[sel] += 1
        self.sim.reset(key, mask)
        self._draw_preference(sel, key)
        self._started = True
        no = torch.zeros(b, 1, dtype=torch.bool, device=self.device)
        event = torch.full((b,), keys.EVENT_RUNNING, dtype=torch.long, device=self.device)
        out = self._observation(event, self.sim.distance_now())
        out[keys.DONE] = no
        out[keys.TERMINATED] = no.clone()
        out[keys.TRUNCATED] = no.clone()
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        res = self.sim.step(tensordict.get(keys.ACTION), self._key)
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

    def _draw_preference(self, sel: Tensor, key: Tensor) -> None:
        """New preferences for the reset envs ``sel`` (B,) bool from their episode keys ``key`` (k,)."""
        pr = self.cfg.preference
        if not pr.random:
            return
        dev, f = self.device, self.float_dtype
        u = uniform(key, (3,), f, TAG["preference"])
        sd_lo, sd_hi = pr.social_distance_range
        sp_lo, sp_hi = pr.speed_fraction_range
        sides = torch.tensor([float(v) for v in pr.sides], dtype=f, device=dev)
        side = sides[(u[:, 1] * len(sides)).long().clamp_max(len(sides) - 1)]
        new = torch.stack([sd_lo + (sd_hi - sd_lo) * u[:, 0], side, sp_lo + (sp_hi - sp_lo) * u[:, 2]], dim=-1)
        self._preference[sel] = new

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
