"""PPO on the teachers' true social reward (``algo.train_reward: preference``), and the pieces of it that the
feedback stage's ``oracle`` control shares (`navidiff.train.rlhf.PreferenceFeedback`).

The true social reward of a step (``navidiff-pref-v1``, `navidiff.rlhf.teachers.social_reward`) is the env
reward minus ``dt (w_dist dist + w_speed speed + w_side side)``: the preferred gap's shortfall, the deviation
from the preferred speed and the humans close ahead on the wrong side, with the ``preference_reward``
weights of the config (``reward=preference``). With ``train_reward: preference`` the PPO stage trains on it
instead of the env reward alone (the paper's PPO stage trains on the env reward: ``train_reward: env``), so
that pre-training itself rewards following I_C (docs/training.md § The pre-training reward).

``algo.train_reward_weights.w_pass`` (this stage only; the teachers have no such term) subtracts ``w_pass`` per
wrong-side pass, a pass as `navidiff.eval.compliance` counts it (a human within the side radius crossing from
ahead to abeam-or-behind during the step, on the side the request does not ask for): the event the
``side_compliance`` metric scores, where ``w_side`` charges every step a close human is ahead on the wrong side.
"""
from __future__ import annotations

from typing import Any

from omegaconf import DictConfig
from tensordict import TensorDictBase

import torch
from torch import Tensor

from navidiff import keys
from navidiff.eval.compliance import step_passes
from navidiff.rlhf.segments import STATE_KEYS
from navidiff.rlhf.teachers import SocialRewardConfig, social_reward

__all__ = ["STAGE_ONLY_WEIGHTS", "TrueReward", "keep_env_reward", "relabel_true", "social_config", "true_return",
           "wrong_passes"]

STAGE_ONLY_WEIGHTS = ("w_pass",)  # algo.train_reward_weights fields that are not SocialRewardConfig's


def social_config(cfg: DictConfig, stage: bool = False) -> SocialRewardConfig:
    """The teachers' weights (``cfg.preference_reward``, defaults where absent) at the env's time step; with
    ``stage`` those of the PPO stage's own reward: ``cfg.algo.train_reward_weights`` over them."""
    weights = dict(cfg.get("preference_reward") or {})
    if stage:
        weights.update({k: v for k, v in dict(cfg.algo.get("train_reward_weights") or {}).items()
                        if v is not None and k not in STAGE_ONLY_WEIGHTS})
    return SocialRewardConfig(**weights, dt=float(cfg.env.time_step))


def keep_env_reward(batch: TensorDictBase) -> TensorDictBase:
    """Copies a collected batch's ``("next", "reward")`` to ``("next", "env_reward")`` (before any relabel)."""
    return batch.set((keys.NEXT, keys.ENV_REWARD), batch.get((keys.NEXT, keys.REWARD)).clone())


def relabel_true(batch: TensorDictBase, social: SocialRewardConfig) -> TensorDictBase:
    """``("next", "reward")`` of a collected (B, T) batch <- the true social reward of each step, from the pre-action
    state and the executed velocity (the next robot state's vx, vy); the env reward must be kept already."""
    nxt = batch.get(keys.NEXT)
    env_r = nxt.get(keys.ENV_REWARD)
    steps = batch.select(*STATE_KEYS).set(keys.ACTION, nxt.get(keys.ROBOT_STATE)[..., 2:4])
    steps.set(keys.REWARD, env_r.reshape(batch.batch_size))
    return batch.set((keys.NEXT, keys.REWARD), social_reward(steps, social).reshape(env_r.shape))


def wrong_passes(batch: TensorDictBase, radius: float) -> Tensor:
    """(B, T) the number of humans each step of a collected batch passes on the side its preference does not ask
    for (none where the preference asks for no side); the pass of `navidiff.eval.compliance.step_passes`, from
    the pre-action state, the next state and the executed velocity (the next robot state's vx, vy)."""
    nxt = batch.get(keys.NEXT)
    robot, robot_b = batch.get(keys.ROBOT_STATE), nxt.get(keys.ROBOT_STATE)
    agents, agents_b = batch.get(keys.AGENTS), nxt.get(keys.AGENTS)
    present = (batch.get(keys.AGENT_MASK) & ~batch.get(keys.AGENT_IS_STATIC)
               & nxt.get(keys.AGENT_MASK) & ~nxt.get(keys.AGENT_IS_STATIC))
    passed, side = step_passes(agents[..., 0:2] - robot[..., None, 0:2], agents_b[..., 0:2] - robot_b[..., None, 0:2],
                               robot_b[..., 2:4], robot[..., 7], present, radius)
    wanted = batch.get(keys.PREFERENCE)[..., 1].round().to(torch.long)
    wrong = passed & (side != wanted.unsqueeze(-1)) & (wanted != 0).unsqueeze(-1)
    return wrong.sum(-1)


def true_return(terms: dict[str, float], social: SocialRewardConfig) -> float:
    """The discounted true social return of a validation rollout's `navidiff.train.loop.validation_terms`."""
    return float(terms["env"] - social.dt * (social.w_dist * terms["dist"] + social.w_speed * terms["speed"]
                                             + social.w_side * terms["side"]))


class TrueReward:
    """The `navidiff.train.on_policy.run_ppo` reward hook of ``algo.train_reward: preference``: every batch is
    relabelled with the true social reward before its advantages (the env reward kept at
    ``("next", "env_reward")``); validation's trained return is the true one. No labels, no model, no state.
    ``algo.train_reward_weights`` replaces the teachers' weights for this stage only (``w_pass``: module docstring;
    validation's trained return leaves it out)."""

    def __init__(self, cfg: DictConfig) -> None:
        self.social = social_config(cfg, stage=True)
        self.w_pass = float((cfg.algo.get("train_reward_weights") or {}).get("w_pass") or 0.0)

    def on_batch(self, batch: TensorDictBase) -> TensorDictBase:
        batch = relabel_true(keep_env_reward(batch), self.social)
        if self.w_pass > 0:  # per wrong-side pass (module docstring)
            reward = batch.get((keys.NEXT, keys.REWARD))
            wrong = wrong_passes(batch, self.social.side_radius).to(reward.dtype).reshape(reward.shape)
            batch.set((keys.NEXT, keys.REWARD), reward - self.w_pass * wrong)
        return batch

    def maybe_update(self, frames: int, buffer: Any) -> dict[str, float]:
        return {}

    def relabel(self, batch: TensorDictBase) -> TensorDictBase:
        return batch

    def trained_return(self, terms: dict[str, float]) -> float:
        return true_return(terms, self.social)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass
