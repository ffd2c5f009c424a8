"""One entry point for every training recipe: dispatch on ``cfg.algo.name`` and chain the stages.

* ``ppo``: `navidiff.train.on_policy.run_ppo`.
* ``sac``: `navidiff.train.off_policy.run_sac` (environment reward).
* ``rlhf``: `navidiff.train.rlhf.run_rlhf` (SAC on a reward learned from preferences).

When the config has a ``pretrain`` node (an ``algo/ppo`` config, e.g. ``experiment=navidiff``), SAC /
RLHF first run that PPO stage in ``<run_dir>/pretrain`` (its own checkpoint, resume and test
evaluation: the "before" row) and then fine-tune from its ``checkpoint.pt`` (``algo.init_from``).
Each stage resumes on its own, so the same command continues a killed pipeline where it stopped.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

__all__ = ["ALGORITHMS", "pretrain_config", "run_training"]

ALGORITHMS = ("ppo", "sac", "rlhf")


def pretrain_config(cfg: DictConfig) -> DictConfig:
    """The PPO stage of a pipeline: ``cfg`` with ``algo = cfg.pretrain`` in ``<run_dir>/pretrain``."""
    sub = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    with open_dict(sub):
        sub.algo = sub.pretrain
        sub.pretrain = None
        sub.run_dir = str(Path(cfg.run_dir) / "pretrain")
    return sub


def run_training(cfg: DictConfig) -> dict[str, Any]:
    """Runs the training stage(s) of ``cfg``; returns the last stage's summary (``stages`` lists them all)."""
    name = cfg.algo.get("name")
    if name not in ALGORITHMS:
        raise ValueError(f"algo.name={name!r}: unknown algorithm; allowed: {', '.join(ALGORITHMS)}")
    if name == "ppo":
        from navidiff.train.on_policy import run_ppo

        return run_ppo(cfg)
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
    if name == "sac":
        from navidiff.train.off_policy import run_sac

        result = run_sac(cfg)
    else:
        from navidiff.train.rlhf import run_rlhf

        result = run_rlhf(cfg)
    return {**result, "stages": [*stages, result]}
