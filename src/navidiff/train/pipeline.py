"""One entry point for every training recipe: dispatch on ``cfg.algo.name`` and chain the stages.

* ``ppo``: `navidiff.train.on_policy.run_ppo`.
* ``sac``: `navidiff.train.off_policy.run_sac` (environment reward).
* ``rlhf``: `navidiff.train.rlhf.run_rlhf` (SAC on a reward learned from preferences).
* ``rlhf_ppo``: the same feedback stage on `navidiff.train.on_policy.run_ppo` (PPO on the learned reward).
* ``value``: `navidiff.train.value.run_value` (CrowdNav's imitation + deep V-learning of a value network).
* ``none``: no training; the non-learned ``cfg.policy`` (ORCA, social force, ...) is evaluated on
  the test protocol into ``run_dir`` (Table I rows of the non-learned baselines).

When the config has a ``pretrain`` node (an ``algo/ppo`` config, e.g. ``experiment=navidiff``), SAC /
RLHF (either) first run that PPO stage in ``<run_dir>/pretrain`` (its own checkpoint, resume and test
evaluation: the "before" row) and then fine-tune from its ``checkpoint.pt`` (``algo.init_from``); with
``side_habit_episodes`` > 0 and a side-mirrored actor, with the canonical side its passing habit serves
(`navidiff.train.habit`). Each stage resumes on its own, so the same command continues a killed pipeline where it stopped.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from navidiff.train.habit import apply_side_habit, check_side_habit

__all__ = ["ALGORITHMS", "pretrain_config", "run_training"]

ALGORITHMS = ("ppo", "sac", "rlhf", "rlhf_ppo", "value", "none")


def pretrain_config(cfg: DictConfig) -> DictConfig:
    """The PPO stage of a pipeline: ``cfg`` with ``algo = cfg.pretrain`` in ``<run_dir>/pretrain``."""
    sub = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    with open_dict(sub):
        sub.algo = sub.pretrain
        sub.pretrain = None
        sub.run_dir = str(Path(cfg.run_dir) / "pretrain")
    return sub


def evaluate_only(cfg: DictConfig) -> dict[str, Any]:
    """``algo=none``: evaluates ``cfg.policy`` into ``run_dir`` (skipped when its metrics.json exists)."""
    from navidiff.envs.factory import apply_threads, to_env_config
    from navidiff.eval.evaluate import evaluate
    from navidiff.policies.factory import make_policy

    apply_threads(cfg)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml")
    done = (run_dir / "metrics.json").exists()
    result: dict[str, Any] = {"run_dir": str(run_dir), "iteration": 0, "iterations": 0, "frames": 0, "seconds": 0.0,
                              "wall_seconds": 0.0, "fps": float("nan"), "resumed_from": 0, "finished": True,
                              "last": {}, "validation": {}}
    if not done:
        policy = make_policy(cfg.policy, to_env_config(cfg.env).validate())
        result["eval"] = evaluate(policy, cfg, run_dir, policy_name=str(cfg.experiment_name))
    return result


def run_training(cfg: DictConfig) -> dict[str, Any]:
    """Runs the training stage(s) of ``cfg``; returns the last stage's summary (``stages`` lists them all)."""
    name = cfg.algo.get("name")
    if name not in ALGORITHMS:
        raise ValueError(f"algo.name={name!r}: unknown algorithm; allowed: {', '.join(ALGORITHMS)}")
    from navidiff.eval.config_check import check_eval_config

    check_eval_config(cfg, settings=bool(cfg.train.get("final_eval", True)))  # now, not after the training
    if name == "ppo":
        from navidiff.train.on_policy import run_ppo

        return run_ppo(cfg)
    if name == "none":
        return evaluate_only(cfg)
    if name == "value":
        if cfg.get("pretrain"):
            raise ValueError("algo=value: a `pretrain` (PPO) stage cannot precede value learning; pretrain=null")
        from navidiff.train.value import run_value

        return run_value(cfg)
    if name == "rlhf_ppo":
        from navidiff.objectives.ppo import check_algo
        from navidiff.train.loop import check_best_policy

        check_algo(cfg.algo)
        check_best_policy(cfg.algo)
    else:
        from navidiff.train.off_policy import check_sac

        check_sac(cfg.algo, pretrained=bool(cfg.get("pretrain")))  # before a PPO stage that may take hours
    if name in ("rlhf", "rlhf_ppo"):
        from navidiff.train.rlhf import check_rlhf

        check_rlhf(cfg.algo)
    check_side_habit(cfg)
    stages: list[dict[str, Any]] = []
    if cfg.get("pretrain"):
        from navidiff.train.on_policy import run_ppo

        if cfg.algo.get("init_from"):
            raise ValueError(f"algo.init_from={cfg.algo.init_from!r} and a `pretrain` stage: give one of them "
                             "(pretrain=null to fine-tune an existing checkpoint)")
        first = run_ppo(pretrain_config(cfg))
        stages.append(first)
        if not first["finished"]:
            return {**first, "stages": stages}
        cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        with open_dict(cfg):
            cfg.algo.init_from = str(Path(first["run_dir"]) / "checkpoint.pt")
        cfg = apply_side_habit(cfg, Path(first["run_dir"]))  # a mirrored actor's habit side (navidiff.train.habit)
    if name == "sac":
        from navidiff.train.off_policy import run_sac

        result = run_sac(cfg)
    else:
        from navidiff.train.rlhf import run_rlhf

        result = run_rlhf(cfg)
    return {**result, "stages": [*stages, result]}
