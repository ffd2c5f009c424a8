"""PPO on the batched crowd env: build env, models, loss, collector, logger, then an explicit loop.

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
from torch.nn.parameter import UninitializedParameter
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, RewardSum
from torchrl.envs.utils import ExplorationType
from tqdm import tqdm

from navidiff import keys
from navidiff.deploy.policy import make_deploy_policy
from navidiff.envs.action_frame import RobotCentricAction, action_frame_of
from navidiff.envs.factory import apply_threads, make_env
from navidiff.eval.evaluate import TEST_SEED_BASE, evaluate, evaluate_setting
from navidiff.objectives.ppo import check_algo, frames_per_batch, normalize_advantage
from navidiff.models.factory import make_eps_aux_loss
from navidiff.train.checkpoint import CHECKPOINT_VERSION, atomic_save, load_checkpoint, warm_start
from navidiff.train.logging import make_logger

__all__ = [
    "EPISODE_RETURN", "VALIDATION_SEED_BASE", "episode_stats", "make_collector", "make_loss", "make_models",
    "make_optimizer", "make_train_env", "run_ppo", "update", "validate", "validation_seed",
]

VALIDATION_SEED_BASE = 1_000_000_000  # validation stream; training seeds stay below, tests above (TEST_SEED_BASE)
EPISODE_RETURN = "episode_return"  # undiscounted return so far, written by RewardSum (training statistics only)
RESUME_KEYS = ("env", "model", "algo", "seed", "history", "dtype", "action_frame")  # must match to resume a run


def validation_seed(humans: int) -> int:
    """Seed of the validation episodes with ``humans`` humans (never a training or test seed)."""
    return VALIDATION_SEED_BASE + int(humans)


def make_train_env(cfg: DictConfig) -> EnvBase:
    """``make_env(cfg)`` with ``algo.num_envs`` envs seeded with ``cfg.seed``, `RewardSum` and, when
    the actor commands in the robot-centric frame (``action_frame: robot``, holonomic robot),
    `RobotCentricAction`."""
    env = make_env(cfg, batch_size=int(cfg.algo.num_envs), seed=int(cfg.seed))
    if action_frame_of(str(cfg.action_frame), str(cfg.env.robot.kinematics)) == "robot":
        env.append_transform(RobotCentricAction())
    env.append_transform(RewardSum(in_keys=[keys.REWARD], out_keys=[EPISODE_RETURN]))
    return env


def make_models(cfg: DictConfig, env: EnvBase) -> tuple[TensorDictModule, TensorDictModule]:
    """Actor (ProbabilisticActor) and critic (ValueOperator) from ``cfg.model`` for ``env``."""
    from navidiff.models.factory import make_actor, make_critic

    actor, critic = make_actor(cfg.model, env), make_critic(cfg.model, env)
    if any(isinstance(p, UninitializedParameter) for m in (actor, critic) for p in m.parameters()):
        with torch.no_grad():  # lazy layers get their shapes before the optimizer sees them
            td = env.fake_tensordict()
            actor(td), critic(td)
    return actor, critic


def make_loss(cfg: DictConfig, actor: TensorDictModule, critic: TensorDictModule) -> tuple[Any, Any]:
    """The ``algo`` node's builder (``_target_``) called as ``builder(cfg.algo, actor, critic)``."""
    return hydra.utils.get_method(cfg.algo._target_)(cfg.algo, actor, critic)


def make_optimizer(algo: DictConfig, loss: torch.nn.Module) -> torch.optim.Adam:
    """Adam over actor and critic parameters (NaviSTAR: one Adam, lr 4e-5, eps 1e-5)."""
    return torch.optim.Adam(loss.parameters(), lr=float(algo.lr), eps=float(algo.adam_eps))


def make_collector(env: EnvBase, actor: TensorDictModule, algo: DictConfig, total_frames: int) -> Collector:
    """Single-process `Collector` of ``num_envs x rollout_steps`` frames per batch, sampling actions."""
    return Collector(env, actor, frames_per_batch=frames_per_batch(algo), total_frames=int(total_frames),
                     exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)


def update(batch: TensorDictBase, loss: Any, gae: Any, optim: torch.optim.Optimizer, algo: DictConfig,
           generator: torch.Generator, aux: Any = None) -> dict[str, float]:
    """GAE, batch advantage normalisation, ``epochs x minibatches`` clipped-PPO steps; mean diagnostics.

    ``aux`` (``td -> scalar``, e.g. the diffusion actor's epsilon-MSE, `make_eps_aux_loss`) is added
    to each minibatch's loss as ``loss_eps``.
    """
    with torch.no_grad():
        gae(batch)
    flat = batch.reshape(-1)
    if algo.normalize_advantage:
        normalize_advantage(flat, gae.tensor_keys.advantage)
    n, m = flat.numel(), int(algo.minibatches)
    size = n // m  # NaviSTAR's BatchSampler(drop_last=True)
    params = [p for g in optim.param_groups for p in g["params"]]
    sums: dict[str, float] = {}
    for _ in range(int(algo.epochs)):
        perm = torch.randperm(n, generator=generator)
        for i in range(m):
            mb = flat[perm[i * size:(i + 1) * size]]
            out = loss(mb)
            if aux is not None:
                out["loss_eps"] = aux(mb)
            total = sum(v for k, v in out.items() if k.startswith("loss_"))
            optim.zero_grad(set_to_none=True)
            total.backward()
            grad = torch.nn.utils.clip_grad_norm_(params, float(algo.max_grad_norm))
            optim.step()
            stats = {k: float(v.detach()) for k, v in out.items() if v.numel() == 1}
            stats["loss"], stats["grad_norm"] = float(total.detach()), float(grad)
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
    steps = int(algo.epochs) * m
    return {k: v / steps for k, v in sums.items()}


def episode_stats(batch: TensorDictBase) -> dict[str, float]:
    """Episodes that ended in ``batch``: count, success / collision / timeout rates, return, length."""
    nxt = batch.get(keys.NEXT)
    done = nxt.get(keys.DONE).reshape(batch.shape)
    event = nxt.get(keys.EVENT)[done]
    n = int(done.sum())
    out: dict[str, float] = {"episodes": float(n), "reward_mean": float(nxt.get(keys.REWARD).mean())}
    for code in (keys.EVENT_SUCCESS, keys.EVENT_COLLISION, keys.EVENT_TIMEOUT):
        out[f"{keys.EVENT_NAMES[code]}_rate"] = float((event == code).sum()) / n if n else math.nan
    out["episode_return"] = float(nxt.get(EPISODE_RETURN).reshape(batch.shape)[done].mean()) if n else math.nan
    out["episode_length"] = float(nxt.get(keys.STEP_COUNT)[done].float().mean()) if n else math.nan
    return out


@torch.no_grad()
def validate(policy: TensorDictModule, cfg: DictConfig, episodes: int, humans: int | None = None) -> dict[str, Any]:
    """``episodes`` fixed validation episodes (seed ``validation_seed(humans)``), the eval metrics.

    Same rollout and metrics as the test protocol (``navidiff.eval``), on a seed stream disjoint
    from training (``cfg.seed`` < ``VALIDATION_SEED_BASE``) and test (``TEST_SEED_BASE``) seeds.
    """
    humans = int(cfg.env.num_humans if humans is None else humans)
    summary, _, _ = evaluate_setting(policy, cfg, humans, int(episodes), seed=validation_seed(humans), bootstrap=0)
    return summary


def _mismatch(old: Any, new: Any, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two plain config containers."""
    if isinstance(old, dict) and isinstance(new, dict):
        return [d for k in sorted(set(old) | set(new)) for d in _mismatch(old.get(k), new.get(k), f"{prefix}{k}.")]
    return [] if old == new else [prefix.rstrip(".")]


def load_resumable(ckpt_path: Path, config: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint at ``ckpt_path``; raises naming the fields when it belongs to another config (`RESUME_KEYS`)."""
    ckpt = load_checkpoint(ckpt_path)
    diff = [d for k in RESUME_KEYS for d in _mismatch({k: ckpt["config"].get(k)}, {k: config.get(k)})]
    if diff:
        raise ValueError(f"run_dir={str(ckpt_path.parent)!r} holds a checkpoint of a different config "
                         f"({', '.join(diff)} differ); pick another run_dir / experiment_name, or train.resume=false "
                         "to start over")
    return ckpt


def validate_and_keep_best(actor: TensorDictModule, deploy: TensorDictModule, cfg: DictConfig, state: dict[str, Any],
                           row: dict[str, Any], save_policy: Any) -> dict[str, Any]:
    """Validation of the deterministic policy into ``row`` (``val_*``); a new best is saved as policy_best.pt."""
    actor.eval()
    val = validate(deploy, cfg, int(cfg.train.eval_episodes))
    actor.train()
    row.update({f"val_{k}": val[k] for k in ("success_rate", "collision_rate", "timeout_rate", "discounted_return",
                                              "navigation_time", "social_score")})
    if val["success_rate"] is not None and val["success_rate"] > state["best_success"]:
        state["best_success"] = float(val["success_rate"])
        save_policy("policy_best.pt")
    return val


def checkpoint_or_stop(tr: DictConfig, it: int, start_iter: int, n_iter: int, save_checkpoint: Any) -> bool:
    """End of iteration ``it``: checkpoint every ``train.checkpoint_every``, at the end and at a
    ``train.max_iterations`` stop; returns True when this invocation stops here."""
    stopped = tr.max_iterations is not None and it - start_iter >= int(tr.max_iterations) and it < n_iter
    if it == n_iter or stopped or (tr.checkpoint_every and it % int(tr.checkpoint_every) == 0):
        save_checkpoint()
    return bool(stopped)


def make_policy_saver(deploy: TensorDictModule, config: dict[str, Any], state: dict[str, Any], run_dir: Path) -> Any:
    """``save_policy(name)``: the deployable policy with its config, iteration and frames, atomically into run_dir."""
    def save_policy(name: str) -> None:
        deploy.reset()
        atomic_save({"policy": deploy, "config": config, "iteration": state["iteration"],
                     "frames": state["frames"]}, run_dir / name)
    return save_policy


def log_iteration(state: dict[str, Any], row: dict[str, Any], logger: Any, bar: Any, frames: int,
                  t_last: float) -> None:
    """End of an iteration that started at ``t_last``: wall-clock into state and row, the CSV / wandb row,
    the progress bar."""
    state["wall_seconds"] += time.perf_counter() - t_last
    row["wall_seconds"] = round(state["wall_seconds"], 3)
    logger.log(row, step=row["iteration"])
    bar.update(frames)
    best = f"{state['best_success']:.2f}" if state["best_success"] >= 0 else "-"
    bar.set_postfix(fps=f"{row['fps']:.0f}", success=f"{row.get('success_rate', math.nan):.2f}",
                    ret=f"{row.get('episode_return', math.nan):.2f}", best_val=best, refresh=False)


def run_summary(run_dir: Path, state: dict[str, Any], n_iter: int, start_iter: int, row: dict[str, Any],
                val: dict[str, Any]) -> dict[str, Any]:
    """The dict a trainer returns (recipes/train.py prints it); ``updates`` when the state counts them."""
    out: dict[str, Any] = {"run_dir": str(run_dir), "iteration": state["iteration"], "iterations": n_iter,
                           "frames": state["frames"], "seconds": state["seconds"], "resumed_from": start_iter,
                           "wall_seconds": state["wall_seconds"], "finished": state["iteration"] >= n_iter,
                           "last": row, "validation": val,
                           "fps": state["frames"] / state["seconds"] if state["seconds"] else math.nan}
    if "updates" in state:
        out["updates"] = state["updates"]
    return out


def finish(result: dict[str, Any], actor: TensorDictModule, deploy: TensorDictModule, cfg: DictConfig,
           save_policy: Any, was_finished: bool) -> None:
    """A finished run: policy.pt, then the test evaluation (skipped when a finished run already has metrics.json)."""
    if not result["finished"]:
        return
    save_policy("policy.pt")
    if cfg.train.final_eval and not (was_finished and (Path(cfg.run_dir) / "metrics.json").exists()):
        actor.eval()
        result["eval"] = evaluate(deploy, cfg, Path(cfg.run_dir), policy_name=str(cfg.experiment_name),
                                  progress=bool(cfg.train.progress))


def _check_seed(cfg: DictConfig) -> int:
    seed = cfg.seed
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < VALIDATION_SEED_BASE:
        raise ValueError(f"seed={seed!r}: training needs an integer seed in [0, {VALIDATION_SEED_BASE}) "
                         f"(validation seeds start at {VALIDATION_SEED_BASE}, test seeds at {TEST_SEED_BASE})")
    return seed


def run_ppo(cfg: DictConfig) -> dict[str, Any]:
    """Trains (or resumes) the run ``cfg.run_dir``; returns a summary of the run."""
    apply_threads(cfg)
    check_algo(cfg.algo)
    seed, algo, tr = _check_seed(cfg), cfg.algo, cfg.train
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
    state = {"iteration": 0, "frames": 0, "best_success": -1.0, "seconds": 0.0, "wall_seconds": 0.0, "logger": {}}
    ckpt_path = run_dir / "checkpoint.pt"
    if tr.resume and ckpt_path.exists():
        ckpt = load_resumable(ckpt_path, config)
        actor.load_state_dict(ckpt["actor"])
        critic.load_state_dict(ckpt["critic"])
        optim.load_state_dict(ckpt["optimizer"])
        torch.set_rng_state(ckpt["torch_rng"])
        env.base_env.set_rng_state(ckpt["env_rng"])
        sampler.set_state(ckpt["sampler_rng"])
        state = {k: ckpt[k] for k in state}
    elif tr.get("init_from"):
        src = warm_start(str(tr.init_from), {"actor": actor, "critic": critic})
        print(f"warm start: actor and critic from {tr.init_from} ({int(src['frames'])} frames, "
              f"iteration {int(src['iteration'])}); optimizer and counters start fresh", flush=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    logger = make_logger(cfg.logger, run_dir, cfg, state=state["logger"])
    logger.truncate(state["iteration"])  # drop rows after the checkpoint (all of them when starting over)
    deploy = make_deploy_policy(actor, int(cfg.history), str(cfg.env.robot.kinematics), str(cfg.action_frame))

    def save_checkpoint() -> None:
        state["logger"] = logger.state()
        atomic_save({**state, "actor": actor.state_dict(), "critic": critic.state_dict(),
                     "optimizer": optim.state_dict(), "torch_rng": torch.get_rng_state(),
                     "env_rng": env.base_env.get_rng_state(), "sampler_rng": sampler.get_state(),
                     "config": config, "version": CHECKPOINT_VERSION}, ckpt_path)

    save_policy = make_policy_saver(deploy, config, state, run_dir)

    start_iter, row, val = state["iteration"], {}, {}
    stopped = False
    if state["iteration"] < n_iter:
        collector = make_collector(env, actor, algo, (n_iter - state["iteration"]) * fpb)
        bar = tqdm(total=n_iter * fpb, initial=state["frames"], unit="frame", unit_scale=True,
                   disable=not tr.progress, dynamic_ncols=True, desc=str(cfg.experiment_name))
        t_last = time.perf_counter()
        for batch in collector:
            t_collect = time.perf_counter() - t_last
            if algo.anneal_lr:
                for g in optim.param_groups:
                    g["lr"] = float(algo.lr) * (1.0 - state["frames"] / (n_iter * fpb))
            losses = update(batch, loss, gae, optim, algo, sampler, aux)
            collector.update_policy_weights_()
            t_iter = time.perf_counter() - t_last
            state["iteration"] += 1
            state["frames"] += batch.numel()
            state["seconds"] += t_iter
            it = state["iteration"]
            row = {"iteration": it, "frames": state["frames"], "seconds": round(state["seconds"], 3),
                   "fps": batch.numel() / t_iter, "collect_fps": batch.numel() / max(t_collect, 1e-9),
                   "lr": optim.param_groups[0]["lr"], **episode_stats(batch), **losses}
            if tr.eval_every and (it % int(tr.eval_every) == 0 or it == n_iter):
                val = validate_and_keep_best(actor, deploy, cfg, state, row, save_policy)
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
