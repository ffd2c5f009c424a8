"""Off-policy fine-tuning with TorchRL's stock `SACLoss` (model_design.md section 8; docs/training.md).

`run_sac(cfg)` trains ``cfg.algo`` (``algo=sac``) in ``cfg.run_dir``: a `Collector` over the batched
training env, a uniform replay buffer (`LazyTensorStorage`; torchrl's prioritized replay does not
load against torch 2.13), `SACLoss` with an L2 critic, two Q-networks with their own encoder
(``model.encoder``), a learned temperature clamped to ``[min_alpha, max_alpha]`` and target entropy
``-2``, `SoftUpdate` of the target Q-networks. The actor is initialised from a PPO checkpoint
(``algo.init_from``, required for fine-tuning; null trains from scratch) and frozen for the first
``algo.q_warmup_updates`` updates while the Q-networks learn (the PPO critic is a V, not a Q).
``algo.anchor_coeff`` > 0 adds the actor anchor to the pre-trained policy (`navidiff.train.anchor`).

``feedback`` (`navidiff.train.rlhf`) plugs the preference stage in: it relabels every collected
batch with the learned reward before it enters the buffer and, on its schedule, collects labels,
retrains the reward model and relabels the whole buffer.

Checkpoints are atomic and hold the replay buffer too, so a killed run resumes with the same
command and loses at most the frames since the last checkpoint.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Protocol

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.utils import ExplorationType
from torchrl.modules import ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators
from tqdm import tqdm

from navidiff import keys
from navidiff.deploy.policy import deploy_policy_of
from navidiff.envs.factory import apply_threads
from navidiff.models.factory import encoder_in_keys, make_encoder, observation_sizes
from navidiff.models.condition import PREFERENCE_DIM
from navidiff.models.heads import make_mlp, with_extra
from navidiff.train.anchor import PolicyAnchor
from navidiff.train.checkpoint import CHECKPOINT_VERSION, atomic_save, report_resume, warm_start
from navidiff.train.logging import make_logger
from navidiff.train.loop import (
    BEST_STATE, check_best_policy, check_seed, checkpoint_or_stop, env_return, episode_stats, finish,
    load_resumable, log_iteration, make_models, make_policy_saver, make_train_env, run_summary,
    validate_and_keep_best, validate_pretrained,
)

__all__ = ["QValueNet", "check_sac", "make_qvalue", "make_sac_loss", "run_sac"]

STATE_ACTION_VALUE = "state_action_value"  # torchrl's SACLoss default key


class Feedback(Protocol):
    """What `run_sac` needs from a preference stage (`navidiff.train.rlhf.PreferenceFeedback`)."""

    def on_batch(self, batch: TensorDictBase) -> TensorDictBase: ...
    def maybe_update(self, frames: int, buffer: ReplayBuffer) -> dict[str, float]: ...
    def state_dict(self) -> dict[str, Any]: ...
    def load_state_dict(self, state: dict[str, Any]) -> None: ...
    def trained_return(self, terms: dict[str, float]) -> float: ...


class QValueNet(nn.Module):
    """Own encoder + MLP on ``[robot_feat, action (, preference)]``: observation, ``action`` (*b, 2)
    [, ``preference`` (*b, extra_dim)] -> Q (*b, 1)."""

    def __init__(self, encoder: nn.Module, action_dim: int, hidden: tuple[int, ...], extra_dim: int = 0) -> None:
        super().__init__()
        self.encoder = encoder
        self.mlp = make_mlp(encoder.d_model + action_dim + extra_dim, hidden, 1, "relu", out_gain=1.0)

    def forward(self, robot: torch.Tensor, agents: torch.Tensor, mask: torch.Tensor, is_static: torch.Tensor,
                action: torch.Tensor, *extra: torch.Tensor) -> torch.Tensor:
        return self.mlp(with_extra(self.encoder(robot, agents, mask, is_static)[1], (action, *extra)))


def make_qvalue(cfg: DictConfig, env: Any) -> ValueOperator:
    """Q(s, a [, I_C]) (``state_action_value``) with a fresh ``cfg.model.encoder`` and ``algo.q_hidden``;
    ``algo.q_reads_preference``: the Q-MLP reads ``preference`` too (the learned reward depends on it)."""
    sizes = observation_sizes(env)
    reads = cfg.algo.get("q_reads_preference", False)
    if not isinstance(reads, bool):
        raise ValueError(f"algo.q_reads_preference={reads!r}: must be true or false")
    net = QValueNet(make_encoder(cfg.model.encoder, **sizes), 2, tuple(int(h) for h in cfg.algo.q_hidden),
                    extra_dim=PREFERENCE_DIM if reads else 0)
    robot = env.observation_spec[encoder_in_keys(sizes["history"])[0]]
    net = net.to(robot.device).to(robot.dtype)
    return ValueOperator(net, in_keys=[*encoder_in_keys(sizes["history"]), keys.ACTION,
                                       *([keys.PREFERENCE] if reads else [])],
                         out_keys=[STATE_ACTION_VALUE])


def check_sac(algo: DictConfig, pretrained: bool = False) -> None:
    """Start-up checks of ``cfg.algo`` for SAC, naming field, value and what is allowed (``pretrained``: a
    `pretrain` stage will set ``algo.init_from``)."""
    rules = {
        "num_envs": (1, None), "frames_per_batch": (1, None), "total_frames": (1, None), "batch_size": (1, None),
        "buffer_size": (1, None), "updates_per_batch": (1, None), "q_warmup_updates": (0, None),
        "target_update_every": (1, None),
    }
    for name, (lo, _) in rules.items():
        v = algo.get(name)
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"algo.{name}={v!r}: must be an integer >= {lo}")
    for name in ("gamma", "tau"):
        v = algo.get(name)
        if not isinstance(v, (int, float)) or not 0 < v <= 1:
            raise ValueError(f"algo.{name}={v!r}: must be in (0, 1]")
    for name in ("actor_lr", "qvalue_lr", "alpha_lr", "alpha_init", "min_alpha", "max_alpha"):
        v = algo.get(name)
        if not isinstance(v, (int, float)) or not v > 0:
            raise ValueError(f"algo.{name}={v!r}: must be a number > 0")
    if not algo.min_alpha <= algo.alpha_init <= algo.max_alpha:
        raise ValueError(f"algo.alpha_init={algo.alpha_init}: must lie in [algo.min_alpha={algo.min_alpha}, "
                         f"algo.max_alpha={algo.max_alpha}]")
    if algo.frames_per_batch % algo.num_envs:
        raise ValueError(f"algo.frames_per_batch={algo.frames_per_batch}: must be a multiple of "
                         f"algo.num_envs={algo.num_envs}")
    check_anchor(algo, pretrained)
    check_best_policy(algo)


def check_anchor(algo: DictConfig, pretrained: bool = False) -> None:
    """``algo.anchor_coeff`` / ``anchor_bound`` / ``anchor_lr`` / ``anchor_kp``, checked at start-up."""
    coeff, bound, lr = algo.get("anchor_coeff"), algo.get("anchor_bound"), algo.get("anchor_lr")
    if isinstance(coeff, bool) or not isinstance(coeff, (int, float)) or not coeff >= 0:
        raise ValueError(f"algo.anchor_coeff={coeff!r}: must be a number >= 0 (0: plain SAC, no anchor)")
    if bound is not None and (isinstance(bound, bool) or not isinstance(bound, (int, float)) or not bound > 0):
        raise ValueError(f"algo.anchor_bound={bound!r}: must be null (fixed algo.anchor_coeff) or a number > 0 "
                         "(RMS distance to the pre-trained policy, normalised action units)")
    if bound is not None and coeff == 0:
        raise ValueError("algo.anchor_bound is set but algo.anchor_coeff=0: the bound's weight starts at "
                         "algo.anchor_coeff, which must be > 0 (e.g. 1.0)")
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not lr > 0:
        raise ValueError(f"algo.anchor_lr={lr!r}: must be a number > 0")
    kp = algo.get("anchor_kp", 0.0)
    if isinstance(kp, bool) or not isinstance(kp, (int, float)) or not kp >= 0:
        raise ValueError(f"algo.anchor_kp={kp!r}: must be a number >= 0 (0: plain dual ascent)")
    if coeff > 0 and not (algo.get("init_from") or pretrained):
        raise ValueError(f"algo.anchor_coeff={coeff}: the anchor needs a pre-trained policy; set algo.init_from "
                         "(a PPO checkpoint.pt) or a `pretrain` stage, or algo.anchor_coeff=0")


def make_anchor(cfg: DictConfig, env: Any, actor: TensorDictModule) -> PolicyAnchor | None:
    """The anchor of ``actor`` under ``cfg.algo`` (None when ``anchor_coeff`` is 0), to a fresh actor loaded from
    ``algo.init_from`` (so a resumed run anchors to the pre-trained policy, not to its own last weights)."""
    algo = cfg.algo
    if not algo.anchor_coeff:
        return None
    pretrained, _ = make_models(cfg, env)
    warm_start(str(algo.init_from), {"actor": pretrained})
    return PolicyAnchor(actor, pretrained, float(algo.anchor_coeff), algo.anchor_bound, float(algo.anchor_lr),
                        float(algo.get("anchor_kp", 0.0)))


def make_sac_loss(algo: DictConfig, actor: TensorDictModule, qvalue: TensorDictModule) -> tuple[SACLoss, SoftUpdate]:
    """Stock `SACLoss` (L2 critic, 2 Q-nets, learned clamped alpha, TD(0) with ``algo.gamma``) + `SoftUpdate`."""
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", alpha_init=float(algo.alpha_init),
                   min_alpha=float(algo.min_alpha), max_alpha=float(algo.max_alpha), fixed_alpha=False,
                   target_entropy=float(algo.target_entropy), delay_qvalue=True, deactivate_vmap=True)
    loss.set_keys(log_prob=keys.ACTION_LOG_PROB)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=float(algo.gamma))
    return loss, SoftUpdate(loss, tau=float(algo.tau))


def _optimizers(algo: DictConfig, loss: SACLoss) -> dict[str, torch.optim.Optimizer]:
    return {
        "actor": torch.optim.Adam(loss.actor_network_params.values(True, True), lr=float(algo.actor_lr)),
        "qvalue": torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=float(algo.qvalue_lr)),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=float(algo.alpha_lr)),
    }


def sac_update(loss: SACLoss, optims: dict[str, torch.optim.Optimizer], sample: TensorDictBase,
               train_actor: bool, max_grad_norm: float, anchor: PolicyAnchor | None = None) -> dict[str, float]:
    """One SAC step on ``sample``: Q always; actor and alpha unless ``train_actor`` is False (Q warm-up);
    with an ``anchor``, its term joins the actor's loss (``loss_anchor``) and its weight takes its step."""
    out = loss(sample)
    names = ["loss_qvalue"] + (["loss_actor", "loss_alpha"] if train_actor else [])
    anchor_stats: dict[str, float] = {}
    loss_coeff = None
    if anchor is not None and train_actor:
        out["loss_anchor"], loss_coeff, anchor_stats = anchor.loss(sample)
        names.append("loss_anchor")
    for o in optims.values():
        o.zero_grad(set_to_none=True)
    sum(out[n] for n in names).backward()
    if anchor is not None:
        anchor.step(loss_coeff)
    stats: dict[str, float] = {}
    for name, opt in optims.items():
        if name == "actor" and not train_actor or name == "alpha" and not train_actor:
            continue
        params = [p for g in opt.param_groups for p in g["params"]]
        stats[f"grad_norm_{name}"] = float(torch.nn.utils.clip_grad_norm_(params, max_grad_norm))
        opt.step()
    stats.update({k: float(v.detach()) for k, v in out.items() if v.numel() == 1})
    stats.update(anchor_stats)
    return stats


def _buffer(algo: DictConfig) -> ReplayBuffer:
    return ReplayBuffer(storage=LazyTensorStorage(int(algo.buffer_size)), batch_size=int(algo.batch_size))


_BUFFER_DROP = (keys.AGENT_FEAT, keys.COND, keys.CAND_ACTIONS, keys.LED_MU, keys.LED_LOGVAR, keys.PH_FORCE,
                keys.PH_ENERGY, keys.LOC, keys.SCALE)  # recomputed in the loss: keep replay memory small


def run_sac(cfg: DictConfig, feedback: Feedback | None = None) -> dict[str, Any]:
    """Trains (or resumes) the SAC run ``cfg.run_dir``; returns a summary (as `run_ppo`)."""
    apply_threads(cfg)
    algo, tr = cfg.algo, cfg.train
    check_sac(algo)
    seed = check_seed(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    qvalue = make_qvalue(cfg, env)
    with torch.no_grad():
        qvalue(env.fake_tensordict())
    loss, target = make_sac_loss(algo, actor, qvalue)
    optims = _optimizers(algo, loss)
    anchor = make_anchor(cfg, env, actor)
    buffer = _buffer(algo)
    n_iter = math.ceil(int(algo.total_frames) / int(algo.frames_per_batch))
    config = OmegaConf.to_container(cfg, resolve=True)
    state = {"iteration": 0, "frames": 0, "updates": 0, **BEST_STATE, "seconds": 0.0, "wall_seconds": 0.0,
             "logger": {}}
    ckpt_path = run_dir / "checkpoint.pt"

    def snapshot() -> dict[str, Any]:
        """What checkpoint.pt holds besides config and version (the replay buffer included); the resume
        digest hashes the same."""
        return {**state, "actor": actor.state_dict(), "critic": qvalue.state_dict(), "loss": loss.state_dict(),
                "optimizer": {k: o.state_dict() for k, o in optims.items()}, "torch_rng": torch.get_rng_state(),
                "env_rng": env.base_env.get_rng_state(), "sampler_rng": torch.get_rng_state(),
                # a copy: buffer[:] views the whole preallocated storage, which torch.save would write at
                # algo.buffer_size rows (1.1 GB for the default RLHF stage instead of what it holds)
                "buffer": buffer[:].clone() if len(buffer) else None,
                "feedback": feedback.state_dict() if feedback is not None else None,
                "anchor": anchor.state_dict() if anchor is not None else None}

    if tr.resume and ckpt_path.exists():
        ckpt = load_resumable(ckpt_path, config)
        loss.load_state_dict(ckpt["loss"])
        for name, opt in optims.items():
            opt.load_state_dict(ckpt["optimizer"][name])
        torch.set_rng_state(ckpt["torch_rng"])
        env.base_env.set_rng_state(ckpt["env_rng"])
        if ckpt["buffer"] is not None:
            buffer.extend(ckpt["buffer"])
        if feedback is not None:
            feedback.load_state_dict(ckpt["feedback"])
        if anchor is not None:
            anchor.load_state_dict(ckpt["anchor"])
        state = {k: ckpt.get(k, v) for k, v in state.items()}  # keys added since: defaults
        report_resume(ckpt_path, snapshot())
    elif algo.get("init_from"):
        src = warm_start(str(algo.init_from), {"actor": actor})
        print(f"SAC: actor from {algo.init_from} ({int(src['frames'])} frames); Q-networks, alpha and "
              "optimizers start fresh", flush=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    logger = make_logger(cfg.logger, run_dir, cfg, state=state["logger"])
    logger.truncate(state["iteration"])
    deploy = deploy_policy_of(actor, cfg)

    def save_checkpoint() -> None:
        state["logger"] = logger.state()
        atomic_save({**snapshot(), "config": config, "version": CHECKPOINT_VERSION}, ckpt_path)

    save_policy = make_policy_saver(deploy, config, state, run_dir)
    score = env_return if feedback is None else feedback.trained_return  # validation's trained return
    validate_pretrained(actor, deploy, cfg, state, save_policy, score, "SAC")

    start_iter, row, val = state["iteration"], {}, {}
    if state["iteration"] < n_iter:
        collector = Collector(env, actor, frames_per_batch=int(algo.frames_per_batch),
                              total_frames=(n_iter - state["iteration"]) * int(algo.frames_per_batch),
                              exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)
        bar = tqdm(total=n_iter * int(algo.frames_per_batch), initial=state["frames"], unit="frame",
                   unit_scale=True, disable=not tr.progress, dynamic_ncols=True, desc=f"{cfg.experiment_name} sac")
        t_last = time.perf_counter()
        for batch in collector:
            stats_fb: dict[str, float] = {}
            if feedback is not None:
                batch = feedback.on_batch(batch)
            if anchor is not None:
                batch = anchor.label(batch)
            buffer.extend(batch.reshape(-1).exclude(*_BUFFER_DROP))
            state["frames"] += batch.numel()
            if feedback is not None:
                stats_fb = feedback.maybe_update(state["frames"], buffer)
            sums: dict[str, float] = {}
            if len(buffer) >= int(algo.batch_size):
                for _ in range(int(algo.updates_per_batch)):
                    train_actor = state["updates"] >= int(algo.q_warmup_updates)
                    stats = sac_update(loss, optims, buffer.sample(), train_actor, float(algo.max_grad_norm),
                                       anchor)
                    state["updates"] += 1
                    if state["updates"] % int(algo.target_update_every) == 0:
                        target.step()
                    for k, v in stats.items():
                        sums[k] = sums.get(k, 0.0) + v
            collector.update_policy_weights_()
            t_iter = time.perf_counter() - t_last
            state["iteration"] += 1
            state["seconds"] += t_iter
            it = state["iteration"]
            n_up = max(1, int(algo.updates_per_batch)) if sums else 1
            row = {"iteration": it, "frames": state["frames"], "updates": state["updates"],
                   "seconds": round(state["seconds"], 3), "fps": batch.numel() / t_iter,
                   **episode_stats(batch), **{k: v / n_up for k, v in sums.items()}, **stats_fb}
            if tr.eval_every and (it % int(tr.eval_every) == 0 or it == n_iter):
                val = validate_and_keep_best(actor, deploy, cfg, state, row, save_policy, score)
            log_iteration(state, row, logger, bar, batch.numel(), t_last)
            if checkpoint_or_stop(tr, it, start_iter, n_iter, save_checkpoint):
                break
            t_last = time.perf_counter()
        bar.close()
        collector.shutdown()
    result = run_summary(run_dir, state, n_iter, start_iter, row, val)
    finish(result, actor, deploy, cfg, save_policy, start_iter >= n_iter)
    logger.close()
    env.close()
    return result

