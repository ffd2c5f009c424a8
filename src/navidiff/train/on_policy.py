"""PPO on the batched crowd env: build env, models, loss, collector, logger, then an explicit loop.

The steps it shares with SAC (set-up, validation, checkpoints, summary) are in `navidiff.train.loop`.

``run_ppo(cfg)`` trains into the run folder ``cfg.run_dir`` (default
``outputs/<experiment_name>/seed<seed>``: a function of the command, not of the clock), so running
the same command again finds the folder's ``checkpoint.pt`` and continues from it
(``train.resume: true``). Per iteration it collects ``algo.num_envs x algo.rollout_steps`` frames
with a `Collector`, computes GAE under ``no_grad``, normalises the advantages over the batch and
runs ``algo.epochs x algo.minibatches`` Adam steps with joint gradient-norm clipping; it logs one
row (frames, frames/s, the episodes that ended in the batch, losses, approx KL, clip fraction) to
``train.csv`` / wandb, validates every ``train.eval_every`` iterations on the validation seed
stream, and checkpoints atomically every ``train.checkpoint_every`` iterations and at the end. A
finished run saves ``policy.pt`` and, with ``train.final_eval``, evaluates it on the test protocol
(``navidiff.eval.evaluate.evaluate``: metrics.json, table.md, ... in the run folder).
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import hydra.utils
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from tqdm import tqdm

from navidiff.deploy.policy import deploy_policy_of
from navidiff.envs.factory import apply_threads
from navidiff.objectives.ppo import check_algo, frames_per_batch, normalize_advantage
from navidiff.models.factory import make_eps_aux_loss
from navidiff.train.checkpoint import CHECKPOINT_VERSION, atomic_save, report_resume, warm_start
from navidiff.train.logging import make_logger
from navidiff.train.loop import (
    BEST_STATE, check_seed, checkpoint_or_stop, env_return, episode_stats, finish, load_resumable, log_iteration,
    make_models, make_policy_saver, make_train_env, run_summary, validate_and_keep_best, validate_pretrained,
)

__all__ = ["make_collector", "make_loss", "make_optimizer", "run_ppo", "update"]



def make_loss(cfg: DictConfig, actor: TensorDictModule, critic: TensorDictModule) -> tuple[Any, Any]:
    """The ``algo`` node's builder (``_target_``) called as ``builder(cfg.algo, actor, critic)``."""
    return hydra.utils.get_method(cfg.algo._target_)(cfg.algo, actor, critic)


def make_optimizer(algo: DictConfig, loss: torch.nn.Module) -> torch.optim.Adam:
    """Adam over actor and critic parameters (NaviSTAR: one Adam, lr 4e-5, eps 1e-5)."""
    return torch.optim.Adam(loss.parameters(), lr=float(algo.lr), eps=float(algo.adam_eps))


def warm_start_optimizer(optim: torch.optim.Adam, src: dict[str, Any], init: str, algo: DictConfig) -> None:
    """``algo.init_optimizer``: Adam's state (moments, step counts) from the warm-start checkpoint ``src``, with this
    stage's ``lr`` and ``adam_eps``. A fresh Adam's first steps move every weight by about lr whatever its gradient
    (m / sqrt(v) = sign(g) after one step); carried moments scale each step to the gradients the source run saw.
    A checkpoint whose optimizer does not fit (other parameters) raises naming it."""
    try:
        optim.load_state_dict(src["optimizer"])
    except (KeyError, ValueError) as err:
        raise ValueError(f"algo.init_optimizer=true: the optimizer of algo.init_from={init!r} does not fit this "
                         f"stage's parameters ({err}); use the source run's model.* settings or init_optimizer=false") from None
    for g in optim.param_groups:
        g["lr"], g["eps"] = float(algo.lr), float(algo.adam_eps)


def make_collector(env: EnvBase, actor: TensorDictModule, algo: DictConfig, total_frames: int) -> Collector:
    """Single-process `Collector` of ``num_envs x rollout_steps`` frames per batch, sampling actions."""
    return Collector(env, actor, frames_per_batch=frames_per_batch(algo), total_frames=int(total_frames),
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)


def update(batch: TensorDictBase, loss: Any, gae: Any, optim: torch.optim.Optimizer, algo: DictConfig,
           generator: torch.Generator, aux: Any = None, frozen: Any = None) -> dict[str, float]:
    """GAE, batch advantage normalisation, ``epochs x minibatches`` clipped-PPO steps; mean diagnostics.

    ``aux`` (``td -> scalar``, e.g. the diffusion actor's epsilon-MSE, `make_eps_aux_loss`) is added
    to each minibatch's loss as ``loss_eps``. ``frozen`` (parameters, e.g. the actor's): a critic-only
    step, only ``loss_critic`` is minimised and those parameters keep their values (an encoder the
    critic shares with the actor included: only the critic's own layers move).

    ``algo.target_kl`` (null: off): the iteration's remaining updates are skipped at the first minibatch whose
    approximate KL to the collecting policy exceeds ``1.5 x target_kl`` (Stable-Baselines3's early stop), so that
    one iteration cannot move the policy far (a fine-tuning stage's fresh Adam did: KL 6 in its first iteration).
    The diagnostics are means over the updates made; ``updates`` counts them.
    """
    frozen_ids = {id(p) for p in frozen} if frozen is not None else set()
    with torch.no_grad():
        gae(batch)
    flat = batch.reshape(-1)
    if algo.normalize_advantage:
        normalize_advantage(flat, gae.tensor_keys.advantage)
    n, m = flat.numel(), int(algo.minibatches)
    size = n // m  # NaviSTAR's BatchSampler(drop_last=True)
    params = [p for g in optim.param_groups for p in g["params"]]
    sums: dict[str, float] = {}
    target_kl = algo.get("target_kl")
    steps, stopped = 0, False
    for _ in range(int(algo.epochs)):
        perm = torch.randperm(n, generator=generator)
        for i in range(m):
            mb = flat[perm[i * size:(i + 1) * size]]
            out = loss(mb)
            if target_kl is not None and steps > 0 and float(out["kl_approx"].detach()) > 1.5 * float(target_kl):
                stopped = True
                break
            if aux is not None:
                out["loss_eps"] = aux(mb)
            total = out["loss_critic"] if frozen_ids else sum(v for k, v in out.items() if k.startswith("loss_"))
            optim.zero_grad(set_to_none=True)
            total.backward()
            for p in params:
                if id(p) in frozen_ids:
                    p.grad = None  # Adam skips a parameter without a gradient
            grad = torch.nn.utils.clip_grad_norm_(params, float(algo.max_grad_norm))
            optim.step()
            stats = {k: float(v.detach()) for k, v in out.items() if v.numel() == 1}
            stats["loss"], stats["grad_norm"] = float(total.detach()), float(grad)
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            steps += 1
        if stopped:
            break
    return {**{k: v / steps for k, v in sums.items()}, "updates": float(steps)}


def run_ppo(cfg: DictConfig, feedback: Any = None) -> dict[str, Any]:
    """Trains (or resumes) the run ``cfg.run_dir``; returns a summary of the run.

    ``feedback`` (`navidiff.train.rlhf.PreferenceFeedback`, ``algo=rlhf_ppo``; or, with ``algo.train_reward:
    preference``, `navidiff.train.true_reward.TrueReward`, the teachers' true reward): every collected batch goes
    through its ``on_batch`` (kept for segments, relabelled by the current reward model), then its feedback
    round when due (``maybe_update``; a fitted model relabels that batch too) before the PPO update; its
    state is checkpointed; validation scores candidates by its ``trained_return``. With ``algo.init_from``
    (a fine-tuning stage) the actor and critic start from that checkpoint and the pre-trained policy is the
    first best-policy candidate, as in `navidiff.train.off_policy.run_sac`.
    """
    apply_threads(cfg)
    check_algo(cfg.algo)
    seed, algo, tr = check_seed(cfg), cfg.algo, cfg.train
    if feedback is None and algo.get("train_reward", "env") == "preference":  # the true social reward, no labels
        from navidiff.train.true_reward import TrueReward

        feedback = TrueReward(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    optim = make_optimizer(algo, loss)
    aux = make_eps_aux_loss(actor)
    sampler = torch.Generator().manual_seed(seed)
    fpb = frames_per_batch(algo)
    n_iter = math.ceil(int(algo.total_frames) / fpb)
    config = OmegaConf.to_container(cfg, resolve=True)
    state = {"iteration": 0, "frames": 0, **BEST_STATE, "seconds": 0.0, "wall_seconds": 0.0, "logger": {}}
    ckpt_path = run_dir / "checkpoint.pt"

    def snapshot() -> dict[str, Any]:
        """What checkpoint.pt holds besides config and version; the resume digest hashes the same."""
        return {**state, "actor": actor.state_dict(), "critic": critic.state_dict(), "optimizer": optim.state_dict(),
                "torch_rng": torch.get_rng_state(), "env_rng": env.base_env.get_rng_state(),
                "sampler_rng": sampler.get_state(),
                "feedback": feedback.state_dict() if feedback is not None else None}

    if tr.resume and ckpt_path.exists():
        ckpt = load_resumable(ckpt_path, config)
        actor.load_state_dict(ckpt["actor"])
        critic.load_state_dict(ckpt["critic"])
        optim.load_state_dict(ckpt["optimizer"])
        torch.set_rng_state(ckpt["torch_rng"])
        env.base_env.set_rng_state(ckpt["env_rng"])
        sampler.set_state(ckpt["sampler_rng"])
        if feedback is not None:
            feedback.load_state_dict(ckpt["feedback"])
        state = {k: ckpt.get(k, v) for k, v in state.items()}  # keys added since: defaults
        report_resume(ckpt_path, snapshot())
    elif algo.get("init_from") or tr.get("init_from"):
        init = str(algo.get("init_from") or tr.init_from)
        src = warm_start(init, {"actor": actor, "critic": critic})
        carry = bool(algo.get("init_optimizer", False))
        if carry:
            warm_start_optimizer(optim, src, init, algo)
        print(f"warm start: actor and critic from {init} ({int(src['frames'])} frames, "
              f"iteration {int(src['iteration'])}); "
              + ("Adam's moments from it, lr and counters this stage's" if carry
                 else "optimizer and counters start fresh"), flush=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    logger = make_logger(cfg.logger, run_dir, cfg, state=state["logger"])
    logger.truncate(state["iteration"])  # drop rows after the checkpoint (all of them when starting over)
    deploy = deploy_policy_of(actor, cfg)

    def save_checkpoint() -> None:
        state["logger"] = logger.state()
        atomic_save({**snapshot(), "config": config, "version": CHECKPOINT_VERSION}, ckpt_path)

    save_policy = make_policy_saver(deploy, config, state, run_dir)
    score = env_return if feedback is None else feedback.trained_return  # validation's trained return
    validate_pretrained(actor, deploy, cfg, state, save_policy, score, "PPO")

    start_iter, row, val = state["iteration"], {}, {}
    if state["iteration"] < n_iter:
        collector = make_collector(env, actor, algo, (n_iter - state["iteration"]) * fpb)
        bar = tqdm(total=n_iter * fpb, initial=state["frames"], unit="frame", unit_scale=True,
                   disable=not tr.progress, dynamic_ncols=True, desc=str(cfg.experiment_name))
        t_last = time.perf_counter()
        for batch in collector:
            t_collect = time.perf_counter() - t_last
            stats_fb: dict[str, float] = {}
            if feedback is not None:  # the learned reward before the advantages: relabel, and a round when due
                batch = feedback.on_batch(batch)
                stats_fb = feedback.maybe_update(state["frames"] + batch.numel(), None)
                if stats_fb.get("rlhf_fitted"):
                    batch = feedback.relabel(batch)
            if algo.anneal_lr:
                for g in optim.param_groups:
                    g["lr"] = float(algo.lr) * (1.0 - state["frames"] / (n_iter * fpb))
            warm = state["frames"] < int(algo.get("critic_warmup_frames", 0))  # the actor waits (fine-tuning)
            losses = update(batch, loss, gae, optim, algo, sampler, aux, actor.parameters() if warm else None)
            collector.update_policy_weights_()
            t_iter = time.perf_counter() - t_last
            state["iteration"] += 1
            state["frames"] += batch.numel()
            state["seconds"] += t_iter
            it = state["iteration"]
            row = {"iteration": it, "frames": state["frames"], "seconds": round(state["seconds"], 3),
                   "fps": batch.numel() / t_iter, "collect_fps": batch.numel() / max(t_collect, 1e-9),
                   "lr": optim.param_groups[0]["lr"], **episode_stats(batch), **losses, **stats_fb,
                   "critic_only": float(warm)}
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
