"""The steps PPO (`navidiff.train.on_policy`) and SAC / RLHF (`navidiff.train.off_policy`) share.

Set-up: `make_train_env` (the batched training env with the robot-centric action transform and
`RewardSum`), `make_models` (actor and critic from ``cfg.model``), `check_seed`, `load_resumable`
(a run folder's checkpoint, refused when it belongs to another config). Each iteration:
`episode_stats` (the episodes that ended in a batch), `validate_and_keep_best` (validation on its
own seed stream, ``policy_best.pt`` on a new best by `is_new_best`), `log_iteration` (CSV / wandb row, progress bar),
`checkpoint_or_stop`. At the end: `run_summary` and `finish` (``policy.pt`` and the test evaluation).
"""
from __future__ import annotations

import math
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch.nn.parameter import UninitializedParameter
from torchrl.envs import EnvBase, RewardSum

from navidiff import keys
from navidiff.envs.action_frame import RobotCentricAction, action_frame_of
from navidiff.envs.speed_cap import SpeedCapAction, check_speed_cap
from navidiff.envs.factory import make_env
from navidiff.eval.compliance import record_preference_terms
from navidiff.eval.evaluate import TEST_SEED_BASE, evaluate, evaluate_setting, load_policy
from navidiff.eval.metrics import discounted_return
from navidiff.train.checkpoint import atomic_save, load_checkpoint

__all__ = [
    "BEST_BY", "BEST_STATE", "EPISODE_RETURN", "RESUME_KEYS", "check_best_policy", "is_new_best",
    "validation_episodes", "VALIDATION_SEED_BASE", "check_seed", "checkpoint_or_stop", "episode_stats",
    "finish", "load_resumable", "log_iteration", "make_models", "make_policy_saver", "make_train_env", "run_summary",
    "TEST_POLICIES", "final_policy_file", "validate", "validate_and_keep_best", "validation_seed",
]

VALIDATION_SEED_BASE = 1_000_000_000  # validation stream; training seeds stay below, tests above (TEST_SEED_BASE)
EPISODE_RETURN = "episode_return"  # undiscounted return so far, written by RewardSum (training statistics only)
RESUME_KEYS = ("env", "model", "algo", "seed", "history", "dtype", "action_frame", "speed_cap")  # must match to resume a run


def validation_seed(humans: int) -> int:
    """Seed of the validation episodes with ``humans`` humans (never a training or test seed)."""
    return VALIDATION_SEED_BASE + int(humans)


def make_train_env(cfg: DictConfig) -> EnvBase:
    """``make_env(cfg)`` with ``algo.num_envs`` envs seeded with ``cfg.seed``, `RewardSum` and, when
    the actor commands in the robot-centric frame (``action_frame: robot``, holonomic robot),
    `RobotCentricAction` (and before it, with ``speed_cap: train``, `SpeedCapAction`)."""
    env = make_env(cfg, batch_size=int(cfg.algo.num_envs), seed=int(cfg.seed))
    if check_speed_cap(cfg.get("speed_cap")) == "train":
        env.append_transform(SpeedCapAction(str(cfg.env.robot.kinematics) == "unicycle"))
    if action_frame_of(str(cfg.action_frame), str(cfg.env.robot.kinematics)) == "robot":
        env.append_transform(RobotCentricAction())
    env.append_transform(RewardSum(in_keys=[keys.REWARD], out_keys=[EPISODE_RETURN]))
    return env


def make_models(cfg: DictConfig, env: EnvBase) -> tuple[TensorDictModule, TensorDictModule]:
    """Actor (ProbabilisticActor) and critic (ValueOperator) from ``cfg.model`` for ``env``."""
    from navidiff.models.factory import make_actor, make_critic

    actor = make_actor(cfg.model, env)
    critic = make_critic(cfg.model, env, actor)
    if any(isinstance(p, UninitializedParameter) for m in (actor, critic) for p in m.parameters()):
        with torch.no_grad():  # lazy layers get their shapes before the optimizer sees them
            td = env.fake_tensordict()
            actor(td), critic(td)
    return actor, critic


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
    """``episodes`` fixed validation episodes (seed ``validation_seed(humans)``), the eval metrics, and under
    ``terms`` the `validation_terms` of the rollout (what `trained return <validate_and_keep_best>` scores).

    Same rollout and metrics as the test protocol (``navidiff.eval``), on a seed stream disjoint
    from training (``cfg.seed`` < ``VALIDATION_SEED_BASE``) and test (``TEST_SEED_BASE``) seeds.
    """
    humans = int(cfg.env.num_humans if humans is None else humans)
    summary, values, record = evaluate_setting(policy, cfg, humans, int(episodes), seed=validation_seed(humans),
                                               bootstrap=0)
    summary["terms"] = validation_terms(record, values, float(cfg.eval.gamma))
    return summary


def validation_terms(record: dict[str, Any], values: dict[str, Any], gamma: float) -> dict[str, float]:
    """Means over the episodes of the discounted sums (`navidiff.eval.metrics.discounted_return`'s discount)
    of the env reward (``env`` = the mean ``discounted_return``) and of each preference term of
    `navidiff.eval.compliance.record_preference_terms`: ``dist`` (m), ``speed`` (m/s), ``speed_rel``
    (speed / v_pref, the learned reward's input), ``side``. Every reward a stage can be trained on and
    validation can score is linear in these (`Feedback.trained_return`), so a candidate scored once can be
    scored again under a later reward model. Without a preference in the record only ``env`` is given."""
    out = {"env": float(values["discounted_return"].double().mean())}
    if "preference" not in record:
        return out
    alive, v_pref, dt = record["alive"].bool(), record["v_pref"], float(record["dt"])
    dist, speed, side = record_preference_terms(record)
    rel = speed / v_pref.to(speed.dtype).clamp_min(1e-6)[:, None]
    for name, term in (("dist", dist), ("speed", speed), ("speed_rel", rel), ("side", side)):
        out[name] = float(discounted_return(term, alive, v_pref, dt, gamma).double().mean())
    return out


def _mismatch(old: Any, new: Any, prefix: str = "", added: list[str] | None = None) -> list[str]:
    """Dotted keys whose values differ between two plain config containers; keys only ``new`` has go to
    ``added`` (with their values) instead, when given."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new)):
            if k not in old and added is not None:
                added.append(f"{prefix}{k}={new[k]!r}")
                continue
            out += _mismatch(old.get(k), new.get(k), f"{prefix}{k}.", added)
        return out
    return [] if old == new else [prefix.rstrip(".")]


def load_resumable(ckpt_path: Path, config: dict[str, Any]) -> dict[str, Any]:
    """The checkpoint at ``ckpt_path``; raises naming the fields when it belongs to another config (`RESUME_KEYS`).

    A field the checkpoint's config lacks (added to navidiff since) does not block the resume: the run
    continues with its current value and a warning names it; a model field that changes a network's
    shape still fails when the weights load.
    """
    ckpt = load_checkpoint(ckpt_path)
    added: list[str] = []
    stored = {k: ckpt["config"][k] for k in RESUME_KEYS if k in ckpt["config"]}
    diff = _mismatch(stored, {k: config[k] for k in RESUME_KEYS if k in config}, added=added)
    if added:
        warnings.warn(f"{ckpt_path}: config fields added since this checkpoint was written resume at their "
                      f"current values: {', '.join(added)}", stacklevel=2)
    if diff:
        raise ValueError(f"run_dir={str(ckpt_path.parent)!r} holds a checkpoint of a different config "
                         f"({', '.join(diff)} differ); pick another run_dir / experiment_name, or train.resume=false "
                         "to start over")
    return ckpt


BEST_BY = ("success", "return", "trained")  # algo.best_by: how validation ranks the candidates for policy_best.pt
BEST_STATE = {"best_success": -1.0, "best_return": -math.inf, "success_floor": -1.0, "best_iteration": -1,
              "best_terms": None}


def validation_episodes(cfg: DictConfig) -> int:
    """Validation episodes of this stage: ``algo.val_episodes`` when set, else ``train.eval_episodes``."""
    n = cfg.algo.get("val_episodes")
    return int(cfg.train.eval_episodes if n is None else n)


def check_best_policy(algo: DictConfig) -> None:
    """``algo.val_episodes`` / ``best_by`` / ``best_success_tolerance`` / ``test_policy``, checked at start-up."""
    n = algo.get("val_episodes")
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
        raise ValueError(f"algo.val_episodes={n!r}: must be null (train.eval_episodes) or an integer >= 1")
    if algo.get("best_by", "success") not in BEST_BY:
        raise ValueError(f"algo.best_by={algo.best_by!r}: allowed: {', '.join(BEST_BY)}")
    tol = algo.get("best_success_tolerance", 0.0)
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not 0.0 <= tol <= 1.0:
        raise ValueError(f"algo.best_success_tolerance={tol!r}: must be a success-rate difference in [0, 1]")
    if algo.get("test_policy") is not None and algo.test_policy not in TEST_POLICIES:
        raise ValueError(f"algo.test_policy={algo.test_policy!r}: allowed: null (train.test_policy), "
                         f"{', '.join(TEST_POLICIES)}")


def is_new_best(val: dict[str, Any], state: dict[str, Any], best_by: str, tolerance: float) -> bool:
    """Whether validation ``val`` beats the best candidate so far; updates ``state`` (`BEST_STATE`) when it does.

    ``success``: a strictly higher success rate. ``return`` / ``trained``: the first candidate (with
    ``algo.init_from``, the pre-trained policy, validated before any update) is kept and sets the floor
    ``its success - tolerance``; a later one wins with success >= floor and a strictly higher mean discounted
    return: of the env reward (``return``, ``val["discounted_return"]``) or of the reward the stage trains on
    (``trained``, ``val["trained_return"]``, against ``state["best_return"]`` as `validate_and_keep_best`
    re-scored it). Ties keep the earlier.
    """
    s = val.get("success_rate")
    if s is None:
        return False
    r = float(val["trained_return" if best_by == "trained" else "discounted_return"])
    first = state["best_iteration"] < 0
    if best_by == "success":
        better = s > state["best_success"]
    else:
        better = first or (s >= state["success_floor"] and r > state["best_return"])
    if better:
        if first:
            state["success_floor"] = float(s) - float(tolerance)
        state.update(best_success=float(s), best_return=r, best_iteration=int(state["iteration"]),
                     best_terms=val.get("terms"))
    return better


VAL_LOGGED = ("success_rate", "collision_rate", "timeout_rate", "discounted_return", "navigation_time",
              "social_score", "trained_return", "preference_cost", "distance_compliance", "speed_error",
              "side_compliance")  # validation values in each row (``val_*``) where the setting has them


def env_return(terms: dict[str, float]) -> float:
    """The trained return of a stage trained on the env reward (PPO, SAC): the env's discounted return."""
    return float(terms["env"])


def validate_and_keep_best(actor: TensorDictModule, deploy: TensorDictModule, cfg: DictConfig, state: dict[str, Any],
                           row: dict[str, Any], save_policy: Any,
                           trained_return: Callable[[dict[str, float]], float] = env_return) -> dict[str, Any]:
    """Validation of the deterministic policy into ``row`` (``val_*`` of `VAL_LOGGED`); a new best
    (`is_new_best` under ``algo.best_by``) is saved as policy_best.pt.

    ``trained_return(terms)``: the mean discounted return, under the reward the stage trains on now, of a
    candidate's `validation_terms`; it scores this candidate (``val["trained_return"]``) and scores the best
    so far again, so that a reward model refitted since the best was validated ranks both alike.
    """
    actor.eval()
    val = validate(deploy, cfg, validation_episodes(cfg))
    actor.train()
    val["trained_return"] = trained_return(val["terms"])
    best_by = str(cfg.algo.get("best_by", "success"))
    if best_by == "trained" and state.get("best_terms") is not None:
        state["best_return"] = trained_return(state["best_terms"])
    row.update({f"val_{k}": val[k] for k in VAL_LOGGED if k in val})
    if is_new_best(val, state, best_by, float(cfg.algo.get("best_success_tolerance", 0.0))):
        save_policy("policy_best.pt")
    return val


def validate_pretrained(actor: TensorDictModule, deploy: TensorDictModule, cfg: DictConfig, state: dict[str, Any],
                        save_policy: Any, trained_return: Callable[[dict[str, float]], float], stage: str) -> None:
    """A fine-tuning stage's first best-policy candidate: with ``algo.init_from``, before any update, the
    pre-trained policy is validated (`validate_and_keep_best`, iteration 0) and saved as policy_best.pt;
    nothing on a resumed run that did it already, or without validation (``train.eval_every`` 0)."""
    if not (cfg.algo.get("init_from") and cfg.train.eval_every and state["iteration"] == 0
            and state["best_iteration"] < 0):
        return
    val = validate_and_keep_best(actor, deploy, cfg, state, {}, save_policy, trained_return)
    print(f"{stage}: pre-trained policy validated on {val['episodes']} episodes: success "
          f"{val['success_rate']:.3f}, discounted return {val['discounted_return']:.3f}, trained return "
          f"{val['trained_return']:.3f} (policy_best.pt until a candidate beats it by algo.best_by="
          f"{cfg.algo.get('best_by', 'success')})", flush=True)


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
    out["best_iteration"] = state.get("best_iteration", -1)  # 0: the pre-trained policy (fine-tuning), -1: none
    return out


TEST_POLICIES = ("last", "best")  # train.test_policy: the policy the final evaluation tests


def final_policy_file(cfg: DictConfig) -> str:
    """``policy.pt`` (the last policy) or, with ``test_policy: best`` (``algo.test_policy``, else
    ``train.test_policy``), ``policy_best.pt`` when the run validated at least once (`is_new_best`; validation
    seeds are disjoint from test seeds)."""
    choice = cfg.algo.get("test_policy") or cfg.train.get("test_policy", "last")
    if choice not in TEST_POLICIES:
        field = "algo.test_policy" if cfg.algo.get("test_policy") else "train.test_policy"
        raise ValueError(f"{field}={choice!r}: allowed: {', '.join(TEST_POLICIES)}")
    best = Path(cfg.run_dir) / "policy_best.pt"
    return "policy_best.pt" if choice == "best" and best.exists() else "policy.pt"


def finish(result: dict[str, Any], actor: TensorDictModule, deploy: TensorDictModule, cfg: DictConfig,
           save_policy: Any, was_finished: bool) -> None:
    """A finished run: policy.pt, then the test evaluation of `final_policy_file` (skipped when a finished run
    already has metrics.json); ``result["tested"]`` names the file, metrics.json's ``tested`` also the iteration
    of ``policy_best.pt`` (0: the pre-trained policy of a fine-tuning stage)."""
    if not result["finished"]:
        return
    save_policy("policy.pt")
    if cfg.train.final_eval and not (was_finished and (Path(cfg.run_dir) / "metrics.json").exists()):
        actor.eval()
        result["tested"] = name = final_policy_file(cfg)
        policy = deploy if name == "policy.pt" else load_policy(Path(cfg.run_dir) / name)
        tested = name if name == "policy.pt" else f"{name} (iteration {result['best_iteration']})"
        result["eval"] = evaluate(policy, cfg, Path(cfg.run_dir), policy_name=str(cfg.experiment_name),
                                  progress=bool(cfg.train.progress), tested=tested)


def check_seed(cfg: DictConfig) -> int:
    """``cfg.seed``, checked: an integer in [0, VALIDATION_SEED_BASE) (validation and test seeds lie above)."""
    seed = cfg.seed
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < VALIDATION_SEED_BASE:
        raise ValueError(f"seed={seed!r}: training needs an integer seed in [0, {VALIDATION_SEED_BASE}) "
                         f"(validation seeds start at {VALIDATION_SEED_BASE}, test seeds at {TEST_SEED_BASE})")
    return seed
