"""PPO objective with NaviSTAR's values: `ClipPPOLoss` + `GAE` from the ``algo`` config node.

NaviSTAR (``SAN-NaviSTAR/onpolicy/ppo.py``, ``crowd_nav/configs/config.py``) optimises::

    total = -min(r A, clip(r, 1 - 0.2, 1 + 0.2) A)                      (policy, A normalised per batch)
            + value_loss_coef * 0.5 * max((V - R)^2, (V_clip - R)^2)      (clipped value loss, coef 0.5)
            - entropy_coef * H                                            (entropy_coef = 0)

with ``V_clip = V_old + clamp(V - V_old, -0.2, 0.2)``. TorchRL's ``loss_critic_type="l2"`` is the
plain squared error (no 0.5), so NaviSTAR's value term is ``critic_coeff = 0.5 * 0.5 = 0.25`` here.
TorchRL's own defaults differ (``entropy_coeff=0.01``, smooth-L1 critic): every value is passed
explicitly from ``conf/algo/ppo.yaml``. With ``entropy_coeff == 0`` the entropy bonus is switched
off (``entropy_bonus=False``): TanhNormal has no closed-form entropy, and a Monte-Carlo estimate
multiplied by 0 would only cost a sample per step.

Advantages are normalised over the whole batch after GAE (NaviSTAR's ``(A - mean) / (std + 1e-5)``),
by :func:`normalize_advantage`, so ClipPPOLoss's per-minibatch normalisation stays off.
"""
from __future__ import annotations

from typing import Any, Mapping

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from navidiff import keys
from navidiff.models.factory import value_head

__all__ = ["ADV_EPS", "CRITIC_LOSS_TYPES", "TRAIN_REWARDS", "TRAIN_REWARD_WEIGHTS", "VALUE_PASSES", "OnePassGAE",
           "SharedEncoderPPOLoss", "check_algo", "check_train_reward_weights", "frames_per_batch", "make_ppo_loss",
           "normalize_advantage", "write_values"]

CRITIC_LOSS_TYPES = ("l2", "l1", "smooth_l1")
TRAIN_REWARDS = ("env", "preference")  # algo.train_reward: env reward, or teachers' true reward (train.true_reward)
VALUE_PASSES = ("one", "two")  # algo.value_pass: V(s') from the next step's V(s) (one critic pass), or torchrl's two
ADV_EPS = 1e-5  # NaviSTAR's epsilon of the advantage normalisation


def _fail(field: str, value: Any, allowed: str) -> None:
    raise ValueError(f"algo.{field}={value!r}: {allowed}")


def check_algo(algo_cfg: DictConfig | Mapping[str, Any]) -> None:
    """Start-up validation of the ``algo`` node; a bad value raises naming field, value and range."""
    a = algo_cfg
    if a.get("name", "ppo") not in ("ppo", "rlhf_ppo"):
        _fail("name", a.get("name"), "make_ppo_loss builds 'ppo' (and 'rlhf_ppo': PPO on a learned reward) only")
    for field in ("num_envs", "rollout_steps", "epochs", "minibatches", "total_frames"):
        v = a[field]
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            _fail(field, v, "must be an integer >= 1")
    if a["minibatches"] > a["num_envs"] * a["rollout_steps"]:
        _fail("minibatches", a["minibatches"], "must not exceed frames_per_batch = num_envs * rollout_steps")
    if not 0.0 < float(a["clip_epsilon"]) < 1.0:
        _fail("clip_epsilon", a["clip_epsilon"], "must be in (0, 1)")
    for field in ("gamma", "lmbda"):
        if not 0.0 <= float(a[field]) <= 1.0:
            _fail(field, a[field], "must be in [0, 1]")
    for field in ("critic_coeff", "entropy_coeff"):
        if float(a[field]) < 0.0:
            _fail(field, a[field], "must be >= 0")
    if a["loss_critic_type"] not in CRITIC_LOSS_TYPES:
        _fail("loss_critic_type", a["loss_critic_type"], f"allowed: {', '.join(CRITIC_LOSS_TYPES)}")
    warm = a.get("critic_warmup_frames", 0)
    if isinstance(warm, bool) or not isinstance(warm, int) or warm < 0:
        _fail("critic_warmup_frames", warm, "must be an integer >= 0 (frames of critic-only updates at the start)")
    if not isinstance(a.get("init_optimizer", False), bool):
        _fail("init_optimizer", a.get("init_optimizer"), "must be true or false (with init_from: start from the source "
              "checkpoint's Adam moments)")
    if a["clip_value"] is not None and float(a["clip_value"]) <= 0.0:
        _fail("clip_value", a["clip_value"], "must be > 0, or null for the unclipped value loss")
    for field in ("lr", "adam_eps", "max_grad_norm"):
        if not float(a[field]) > 0.0:
            _fail(field, a[field], "must be > 0")
    kl = a.get("target_kl")
    if kl is not None and (isinstance(kl, bool) or not isinstance(kl, (int, float)) or not kl > 0):
        _fail("target_kl", kl, "must be null (no early stop) or a number > 0 (an iteration's updates stop at a "
              "minibatch whose approximate KL exceeds 1.5 x target_kl)")
    train_reward = a.get("train_reward", "env")
    if train_reward not in TRAIN_REWARDS:
        _fail("train_reward", train_reward, f"allowed: {', '.join(TRAIN_REWARDS)} (the env reward, or the teachers' "
              "true social reward: env reward + preference_reward terms)")
    if train_reward != "env" and a.get("name") == "rlhf_ppo":
        _fail("train_reward", train_reward, "algo=rlhf_ppo trains on its feedback's reward: must be env (the "
              "teachers' true reward there is algo.learned_reward=oracle)")
    check_train_reward_weights(a.get("train_reward_weights"), train_reward)
    if a.get("value_pass", "one") not in VALUE_PASSES:
        _fail("value_pass", a.get("value_pass"), f"allowed: {', '.join(VALUE_PASSES)}")


TRAIN_REWARD_WEIGHTS = ("w_dist", "w_speed", "w_side", "side_radius", "w_pass")  # algo.train_reward_weights' fields


def check_train_reward_weights(weights: Any, train_reward: str) -> None:
    """``algo.train_reward_weights``: absent, or a mapping of some of `TRAIN_REWARD_WEIGHTS` to null (the
    ``preference_reward`` weight) or, with ``train_reward: preference`` only, a number >= 0 (``side_radius`` > 0)."""
    if weights is None:
        return
    if not isinstance(weights, Mapping):
        _fail("train_reward_weights", weights, f"must be a mapping of some of {', '.join(TRAIN_REWARD_WEIGHTS)}")
    for name, value in weights.items():
        if name not in TRAIN_REWARD_WEIGHTS:
            _fail(f"train_reward_weights.{name}", value, f"unknown weight; allowed: {', '.join(TRAIN_REWARD_WEIGHTS)}")
        if value is None:
            continue
        if train_reward != "preference":
            _fail(f"train_reward_weights.{name}", value, f"only with algo.train_reward=preference (here "
                  f"{train_reward!r}); null otherwise")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0 or (
                name == "side_radius" and value == 0):
            _fail(f"train_reward_weights.{name}", value, "must be a number > 0" if name == "side_radius"
                  else "must be a number >= 0")


def frames_per_batch(algo_cfg: DictConfig | Mapping[str, Any]) -> int:
    """Frames collected per iteration: ``num_envs * rollout_steps`` (NaviSTAR: 50 processes x 50 steps)."""
    return int(algo_cfg["num_envs"]) * int(algo_cfg["rollout_steps"])


def make_ppo_loss(
    algo_cfg: DictConfig | Mapping[str, Any], actor: TensorDictModule, critic: TensorDictModule
) -> tuple[ClipPPOLoss, GAE]:
    """Builds the clipped PPO loss and its GAE estimator (the builder ``conf/algo/ppo.yaml`` targets).

    Keys: the action is ``keys.ACTION``, reward / done / terminated are ``keys.REWARD`` /
    ``keys.DONE`` / ``keys.TERMINATED`` (under ``"next"``), the behaviour log-prob is the actor's
    ``log_prob_keys[0]`` and the value is the critic's (or its `value_head`'s) ``out_keys[0]``. GAE writes the value,
    ``advantage`` and ``value_target`` into the batch; the loss reads them back (the stored value is
    the ``V_old`` of the clipped value loss).

    Args:
        algo_cfg: the ``algo`` node (``clip_epsilon``, ``gamma``, ``lmbda``, ``critic_coeff``,
            ``entropy_coeff``, ``loss_critic_type``, ``clip_value``, ...; see conf/algo/ppo.yaml).
        actor: ProbabilisticActor writing ``keys.ACTION`` and its log-prob.
        critic: ValueOperator writing the state value.

    Returns:
        ``(loss, gae)``: ``loss(td)`` returns ``loss_objective``, ``loss_critic`` (and
        ``loss_entropy`` only if ``entropy_coeff > 0``) plus the diagnostics ``kl_approx``,
        ``clip_fraction``, ``value_clip_fraction``, ``explained_variance``, ``ESS``,
        ``mean_ratio``, ``max_ratio``.
    """
    check_algo(algo_cfg)
    entropy_coeff = float(algo_cfg["entropy_coeff"])
    clip_value = algo_cfg["clip_value"]
    head = value_head(critic)
    loss = (ClipPPOLoss if head is None else SharedEncoderPPOLoss)(
        actor_network=actor,
        critic_network=critic if head is None else head,
        clip_epsilon=float(algo_cfg["clip_epsilon"]),
        entropy_bonus=entropy_coeff > 0.0,
        entropy_coeff=entropy_coeff,
        critic_coeff=float(algo_cfg["critic_coeff"]),
        loss_critic_type=str(algo_cfg["loss_critic_type"]),
        normalize_advantage=False,  # done over the whole batch by normalize_advantage (NaviSTAR)
        clip_value=None if clip_value is None else float(clip_value),
    )
    value_key = (critic if head is None else head).out_keys[0]
    loss.set_keys(
        action=keys.ACTION,
        sample_log_prob=actor.log_prob_keys[0],
        value=value_key,
        reward=keys.REWARD,
        done=keys.DONE,
        terminated=keys.TERMINATED,
    )
    if algo_cfg.get("value_pass", "one") == "one":
        gae = OnePassGAE(critic, gamma=float(algo_cfg["gamma"]), lmbda=float(algo_cfg["lmbda"]))
    else:
        # deactivate_vmap: two plain critic calls (root, next) instead of vmap, which has no batching
        # rule for CPU scaled-dot-product attention and falls back to a slow per-sample loop
        gae = GAE(gamma=float(algo_cfg["gamma"]), lmbda=float(algo_cfg["lmbda"]), value_network=critic,
                  deactivate_vmap=True)
    gae.set_keys(value=value_key, reward=keys.REWARD, done=keys.DONE, terminated=keys.TERMINATED)
    return loss, gae


class SharedEncoderPPOLoss(ClipPPOLoss):
    """`ClipPPOLoss` whose critic is a value head on the actor's ``robot_feat`` (``model.critic.share_encoder``).

    The loss runs the actor first (log-prob) and then the critic on the same tensordict, so the head
    reads the ``robot_feat`` that this minibatch's actor pass has just written, and the value loss's
    gradient reaches the shared encoder: one encoder forward and backward per minibatch, as NaviSTAR's
    actor-critic base. The collected (stale, gradient-free) ``robot_feat`` is dropped first, so a critic
    that ran before the actor would fail on the missing key instead of reading it.
    """

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:  # type: ignore[override]
        return super().forward(tensordict.exclude(keys.ROBOT_FEAT, keys.AGENT_FEAT))


@torch.no_grad()
def write_values(batch: TensorDictBase, critic: TensorDictModule, value_key: str = keys.STATE_VALUE) -> int:
    """``V(s)`` and ``("next", V(s'))`` of a collected (envs, steps) batch with one critic pass over the steps.

    Where the episode goes on (not done) and a later step exists, ``s'`` of step t *is* ``s`` of step
    t + 1 (the collector moves "next" to the root), so its value is copied; the critic runs on the
    "next" observations only at done steps and at the last step of each env. The values equal the
    two-pass ones (torchrl's GAE) to float rounding. A critic that shares the actor's encoder
    (`value_head`) reads V(s) from the ``robot_feat`` the collecting actor wrote (the same weights: the
    update comes after collection). Returns the number of extra next-state rows.
    """
    if batch.batch_dims != 2:
        raise ValueError(f"write_values: needs an (envs, steps) batch, got batch_size {tuple(batch.batch_size)}")
    obs = [k for k in critic.in_keys]
    e, t = batch.shape
    head = value_head(critic)
    if head is not None and keys.ROBOT_FEAT in batch.keys():  # the actor's features of the collected steps
        value = head(batch.select(*head.in_keys).reshape(-1)).get(value_key).reshape(e, t, -1)
    else:
        value = critic(batch.select(*obs).reshape(-1)).get(value_key).reshape(e, t, -1)
    nxt = batch.get(keys.NEXT)
    need = nxt.get(keys.DONE).reshape(e, t).clone()
    need[:, -1] = True
    next_value = torch.empty_like(value)
    next_value[:, :-1] = value[:, 1:]
    next_value[need] = critic(nxt.select(*obs)[need]).get(value_key)
    batch.set(value_key, value)
    batch.set((keys.NEXT, value_key), next_value)
    return int(need.sum())


class OnePassGAE(GAE):
    """torchrl's `GAE` on values from `write_values` (one critic pass instead of two; ``algo.value_pass: one``).

    Built without a value network, so GAE reads ``state_value`` and ``("next", state_value)`` from the
    batch; ``critic`` (``.critic``) writes them first.
    """

    def __init__(self, critic: TensorDictModule, *, gamma: float, lmbda: float) -> None:
        super().__init__(gamma=gamma, lmbda=lmbda, value_network=None)
        self.__dict__["critic"] = critic  # not a submodule: its parameters belong to the loss

    def forward(self, tensordict: TensorDictBase, **kwargs: Any) -> TensorDictBase:  # type: ignore[override]
        with torch.no_grad():
            write_values(tensordict, self.critic, self.tensor_keys.value)
        return super().forward(tensordict, **kwargs)


@torch.no_grad()
def normalize_advantage(batch: TensorDictBase, key: str = "advantage") -> None:
    """NaviSTAR's per-batch normalisation ``(A - mean(A)) / (std(A) + 1e-5)``, in place."""
    adv = batch.get(key)
    batch.set(key, (adv - adv.mean()) / (adv.std() + ADV_EPS))
