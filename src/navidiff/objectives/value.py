"""Value learning of CrowdNav (``algo=value``): targets, replay memory, SGD steps, schedules, config checks.

* Imitation learning: ``V(s_i)`` regresses on the discounted Monte-Carlo return of the demonstration,
  ``sum_t gamma^(max(t - i, 0) dt v_pref) r_t`` over ``t >= i`` (`mc_returns`).
* Deep V-learning: ``V(s_t)`` regresses on ``r_t + gamma^(dt v_pref) V_target(s_{t+1})``, ``r_t`` alone
  when ``s_{t+1}`` is terminal (`td_targets`); targets are computed when the transition is stored, as
  CrowdNav's explorer does, and stay in the memory. ``rl_target=mc`` (a navidiff option) stores the
  episode's discounted return instead (`mc_returns`, as the imitation targets).
* `ValueMemory`: CrowdNav's ``ReplayMemory`` (capacity, oldest overwritten first) of
  (observation, ``value_target``) pairs, shared by both phases.
* `fit_epochs` (IL: passes over the whole memory) and `fit_batches` (RL: random batches): MSE loss,
  SGD with momentum, or Adam (`make_value_optimizer`, ``algo.optimizer``).
"""
from __future__ import annotations

import math
from typing import Any, Iterable

import torch
from omegaconf import DictConfig
from tensordict import TensorDict
from torch import Tensor, nn

from navidiff import keys
from navidiff.train.loop import check_best_policy

__all__ = ["OBS_KEYS", "ValueMemory", "check_value_algo", "check_value_env", "epsilon_at", "epsilon_greedy",
           "fit_batches", "fit_epochs", "make_value_optimizer", "mc_returns", "td_targets", "value_loss"]

OBS_KEYS = (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC)  # what V reads (flat frame)


def mc_returns(reward: Tensor, alive: Tensor, discount: Tensor) -> Tensor:
    """(B, T) rewards, (B, T) bool steps of the episode, (B,) per-step discount -> (B, T) returns.

    ``G_i = sum_{t >= i, alive} discount^(t - i) r_t`` (``discount = gamma^(dt v_pref)``); 0 where not alive.
    """
    out = torch.zeros_like(reward)
    g = reward.new_zeros(reward.shape[0])
    r = torch.where(alive, reward, 0.0)
    for t in range(reward.shape[1] - 1, -1, -1):  # loop over time steps, batched over episodes
        g = r[:, t] + discount * g
        out[:, t] = g
    return torch.where(alive, out, 0.0)


def td_targets(reward: Tensor, terminated: Tensor, discount: Tensor, next_value: Tensor) -> Tensor:
    """(B,) each -> (B,) ``r + discount * V_target(s')``, ``r`` where ``s'`` is terminal."""
    return reward + torch.where(terminated, 0.0, discount * next_value)


def epsilon_at(episode: int, start: float, end: float, decay: int) -> float:
    """CrowdNav's exploration rate after ``episode`` RL episodes: linear from start to end over ``decay``."""
    return start + (end - start) / decay * episode if episode < decay else end


def epsilon_greedy(values: Tensor, epsilon: float, generator: torch.Generator) -> Tensor:
    """(B, A) values -> (B,) indices: the argmax, or with probability ``epsilon`` a uniform random action."""
    b, a = values.shape
    greedy = values.argmax(-1)
    explore = (torch.rand(b, generator=generator) < epsilon).to(values.device)  # a CPU generator, any device
    random = torch.randint(a, (b,), generator=generator).to(values.device)
    return torch.where(explore, random, greedy)


class ValueMemory:
    """Circular memory of (observation, ``value_target``) rows (CrowdNav's ``ReplayMemory``).

    Rows are TensorDicts of batch (n,) with `OBS_KEYS` and ``value_target`` (n, 1). `extend` writes
    at the cursor and wraps, overwriting the oldest rows; `sample` draws ``batch`` rows uniformly
    (with replacement) with a given generator; `contents` is every stored row.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity, self.position, self.size = int(capacity), 0, 0
        self.data: TensorDict | None = None

    def __len__(self) -> int:
        return self.size

    def extend(self, rows: TensorDict) -> None:
        """Appends ``rows`` (n,) in order; with n > capacity only the last ``capacity`` rows stay."""
        n = rows.shape[0]
        if n == 0:
            return
        if self.data is None:
            self.data = rows[:1].expand(self.capacity).clone().zero_()
        index = ((self.position + torch.arange(n)) % self.capacity).to(rows.device)
        if n > self.capacity:
            index, rows = index[-self.capacity:], rows[-self.capacity:]
        self.data[index] = rows
        self.position = (self.position + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def contents(self) -> TensorDict:
        """The stored rows (size,)."""
        if self.data is None:
            raise RuntimeError("ValueMemory is empty")
        return self.data[: self.size]

    def sample(self, batch: int, generator: torch.Generator) -> TensorDict:
        """``batch`` uniformly drawn rows."""
        return self.contents()[torch.randint(self.size, (batch,), generator=generator).to(self.data.device)]

    def state_dict(self) -> dict[str, Any]:
        return {"data": None if self.data is None else self.contents().clone(), "position": self.position,
                "size": self.size, "capacity": self.capacity}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.capacity, self.position, self.size, self.data = int(state["capacity"]), 0, 0, None
        if state["data"] is not None:
            self.extend(state["data"])
        self.position = int(state["position"])


def value_loss(net: nn.Module, batch: TensorDict) -> Tensor:
    """MSE between ``net(*obs)`` (n, 1) and ``value_target`` (n, 1) (CrowdNav's ``nn.MSELoss``)."""
    return nn.functional.mse_loss(net(*(batch.get(k) for k in OBS_KEYS)), batch.get(keys.VALUE_TARGET))


def _step(net: nn.Module, optim: torch.optim.Optimizer, batch: TensorDict) -> float:
    loss = value_loss(net, batch)
    optim.zero_grad(set_to_none=True)
    loss.backward()
    optim.step()
    return float(loss.detach())


def fit_epochs(net: nn.Module, optim: torch.optim.Optimizer, memory: ValueMemory, epochs: int, batch_size: int,
               generator: torch.Generator) -> list[float]:
    """``epochs`` shuffled passes over the memory in batches of ``batch_size`` (the last one smaller);
    returns the mean loss of each epoch (CrowdNav's ``optimize_epoch``)."""
    data = memory.contents()
    out = []
    for _ in range(epochs):
        perm = torch.randperm(len(memory), generator=generator).to(data.device)
        losses = [_step(net, optim, data[perm[i:i + batch_size]]) for i in range(0, len(memory), batch_size)]
        out.append(sum(losses) / len(losses))
    return out


def fit_batches(net: nn.Module, optim: torch.optim.Optimizer, memory: ValueMemory, batches: int, batch_size: int,
                generator: torch.Generator) -> float:
    """``batches`` SGD steps on random batches of the memory; their mean loss (CrowdNav's ``optimize_batch``)."""
    losses = [_step(net, optim, memory.sample(batch_size, generator)) for _ in range(batches)]
    return sum(losses) / len(losses) if losses else math.nan


def make_value_optimizer(algo: DictConfig, params: Iterable[nn.Parameter], lr: float) -> torch.optim.Optimizer:
    """The optimizer of ``algo.optimizer`` at ``lr`` (il_learning_rate, then rl_learning_rate): ``sgd``, CrowdNav's
    SGD with ``algo.momentum``, or ``adam``, RelationalGraphLearning's Adam (torch's default betas and eps)."""
    if algo.get("optimizer", "sgd") == "adam":
        return torch.optim.Adam(params, lr=float(lr))
    return torch.optim.SGD(params, lr=float(lr), momentum=float(algo.momentum))


_INTS = {"num_envs": 1, "il_episodes": 0, "il_num_envs": 1, "il_epochs": 0, "train_episodes": 0,
         "sample_episodes": 1, "train_batches": 0, "batch_size": 1, "capacity": 1, "target_update_interval": 1,
         "epsilon_decay": 1}
_RATES = ("il_learning_rate", "rl_learning_rate")


def check_value_algo(algo: DictConfig) -> None:
    """Start-up checks of ``cfg.algo`` for ``algo=value``, each naming the field, the value and what is allowed."""
    for name, lo in _INTS.items():
        v = algo.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"algo.{name}={v!r}: must be an integer >= {lo}")
    for name in _RATES:
        v = algo.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise ValueError(f"algo.{name}={v!r}: must be a number > 0")
    ranges = {"gamma": (0.0, 1.0, "(0, 1]"), "momentum": (0.0, 1.0, "[0, 1)"), "epsilon_start": (0.0, 1.0, "[0, 1]"),
              "epsilon_end": (0.0, 1.0, "[0, 1]")}
    for name, (lo, hi, text) in ranges.items():
        v = algo.get(name)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi
        ok = ok and not (name == "gamma" and v == 0) and not (name == "momentum" and v == 1)
        if not ok:
            raise ValueError(f"algo.{name}={v!r}: must be a number in {text}")
    v = algo.get("il_safety_space")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
        raise ValueError(f"algo.il_safety_space={v!r}: must be a number >= 0 (m)")
    if algo.get("optimizer", "sgd") not in ("sgd", "adam"):
        raise ValueError(f"algo.optimizer={algo.get('optimizer')!r}: allowed: sgd (CrowdNav), adam (RGL's code)")
    if algo.get("rl_target") not in ("td", "mc"):
        raise ValueError(f"algo.rl_target={algo.get('rl_target')!r}: allowed: td (CrowdNav), mc")
    for name in ("bootstrap_terminal", "store_timeouts"):
        if not isinstance(algo.get(name), bool):
            raise ValueError(f"algo.{name}={algo.get(name)!r}: must be true or false")
    n = algo.get("train_humans")
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"algo.train_humans={n!r}: must be null (env.num_humans) or an integer >= 1")
    hidden = algo.get("value_hidden")
    if hidden is None or isinstance(hidden, (str, int, float)) or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in hidden):
        raise ValueError(f"algo.value_hidden={hidden!r}: must be a list of integers >= 1 ([] = a linear head)")
    check_best_policy(algo)


def check_value_env(env_cfg: Any) -> None:
    """The env must hold CrowdNav's unicycle rotations: ``max_angular_speed * time_step >= pi / 4``."""
    robot = env_cfg.robot
    if robot.kinematics == "unicycle" and robot.max_angular_speed * env_cfg.time_step < math.pi / 4 - 1e-9:
        raise ValueError(f"env.robot.max_angular_speed={robot.max_angular_speed!r}: algo=value's unicycle actions "
                         f"turn up to pi/4 per step, i.e. {math.pi / 4 / env_cfg.time_step:.4f} rad/s at "
                         f"env.time_step={env_cfg.time_step}; allowed: >= that")
