"""The passing habit of a side-mirrored PPO stage, read once before fine-tuning (``side_habit_episodes``).

A `SideMirror` actor runs every side request in one canonical frame, so it learns one passing habit; which
world side that habit takes is settled early in the PPO stage and, with the side reward tried so far, is the
requested one on some seeds and the other on others (docs/metrics.md § Which habit the PPO stage forms). By
the mirror's symmetry a habit on the wrong side is the right habit with the labels swapped: the same networks
with the other canonical side (``model.actor.canonical_side`` -1) pass on the requested side whenever they
passed on the other one. So after the PPO stage the pipeline measures the stage's policy on
``side_habit_episodes`` validation episodes (``env.num_humans`` humans, every episode asking for side -1 or +1,
distance and speed drawn from the env's ranges) and, when fewer than half of its passes are on the requested
side, fine-tunes (and deploys) with the canonical side swapped. The swap is exact for the networks, not for the
share: the robot then meets other crowds (measured on the three PPO stages of 2026-12-22, 200 episodes at 10
humans: 0.78 -> 0.32, 0.35 -> 0.59, 0.80 -> 0.15 when swapped), so a habit near one half gains little. The decision is written to
``<pretrain run>/side_habit.json`` (atomically) and read back on a resume, so a rerun takes the same one; the
PPO stage's policy with the decision applied is ``<pretrain run>/policy_habit.pt`` (the "before" policy of the
fine-tuning stage).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf, open_dict

from navidiff.models.mirror import find_mirror

__all__ = ["HABIT_FILE", "apply_side_habit", "check_side_habit", "habit_policy", "measure_side_habit"]

HABIT_FILE = "side_habit.json"
HABIT_POLICY = "policy_habit.pt"


def check_side_habit(cfg: DictConfig) -> int:
    """``side_habit_episodes`` (int >= 0), checked at start-up."""
    n = cfg.get("side_habit_episodes", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"side_habit_episodes={n!r}: must be an integer >= 0 (0: keep model.actor.canonical_side)")
    return n


def habit_policy(policy: Any) -> Any:
    """The networks' own habit: ``policy`` without its deploy-time preference selection (``select``), which would
    otherwise pass on the requested side for them (the same actor; other policies as given)."""
    from navidiff.deploy.policy import DeployPolicy, rebuild
    from navidiff.deploy.select import SelectSettings

    return rebuild(policy, select=SelectSettings()) if isinstance(policy, DeployPolicy) else policy


def measure_side_habit(policy: Any, cfg: DictConfig, episodes: int) -> dict[str, Any]:
    """Passes on the requested side of ``policy`` over ``episodes`` validation episodes, each asking for side -1
    or +1 (drawn) at a distance and speed drawn from the env's preference ranges: ``{"passes", "on_side",
    "side_compliance"}`` (NaN share when nothing was passed)."""
    from navidiff.eval.evaluate import evaluate_setting
    from navidiff.train.loop import validation_seed

    sided = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    sided.env.preference.sides = [-1, 1]
    humans = int(cfg.env.num_humans)
    _, values, _ = evaluate_setting(policy, sided, humans, int(episodes), seed=validation_seed(humans), bootstrap=0)
    passes, on_side = int(values["passes"].sum()), int(values["passes_on_side"].sum())
    return {"passes": passes, "on_side": on_side, "side_compliance": on_side / passes if passes else float("nan")}


def apply_side_habit(cfg: DictConfig, pretrain_dir: Path) -> DictConfig:
    """``cfg`` (the fine-tuning stage's, modified in place) with ``model.actor.canonical_side`` set from the PPO
    stage in ``pretrain_dir``: measured (and recorded) the first time, read from its ``side_habit.json`` after.
    No-op when ``side_habit_episodes`` is 0 or the actor is not side-mirrored."""
    episodes = check_side_habit(cfg)
    if episodes == 0 or not cfg.model.actor.get("side_mirror", False):
        return cfg
    from navidiff.eval.evaluate import write_json
    from navidiff.files import read_file
    from navidiff.train.checkpoint import atomic_save

    record = pretrain_dir / HABIT_FILE
    if record.exists():
        decision = json.loads(record.read_text())
    else:
        saved = read_file(pretrain_dir / "policy.pt", "checkpoint")  # a run's policy.pt: {"policy", "config", ...}
        policy = saved.get("policy") if isinstance(saved, dict) else None
        mirror = find_mirror(policy) if isinstance(policy, torch.nn.Module) else None
        if mirror is None:
            raise ValueError(f"side_habit_episodes={episodes}: {pretrain_dir / 'policy.pt'} has no side mirror")
        decision = {"episodes": episodes, "humans": int(cfg.env.num_humans), "canonical_side_before": mirror.side(),
                    **measure_side_habit(habit_policy(policy), cfg, episodes)}
        share = decision["side_compliance"]
        decision["canonical_side"] = -mirror.side() if share == share and share < 0.5 else mirror.side()
        if decision["canonical_side"] != mirror.side():  # the PPO stage's policy as the fine-tuning stage starts it
            mirror.canonical_side = float(decision["canonical_side"])
            atomic_save(saved, pretrain_dir / HABIT_POLICY)  # saved holds the policy just swapped
        write_json(record, decision)
    print(f"[side habit] PPO stage: {decision['on_side']} of {decision['passes']} passes on the requested side "
          f"({decision['episodes']} episodes): canonical side {decision['canonical_side']:+.0f}", flush=True)
    with open_dict(cfg):
        cfg.model.actor.canonical_side = int(decision["canonical_side"])
    return cfg
