"""Writes tests/data/policies/*.pt: small saved policies, kept so that tests/test_policy_compat.py can load the
policy.pt files of an older revision (a run's policy.pt pickles its modules: an attribute a later revision adds
to one of their classes breaks every file saved before, unless the class gives it a default).

Each file holds {"policy", "config", "actions"}: the policy as a training run saves it (`deploy_policy_of` of a
fresh actor on experiment=<name>'s model at tiny sizes) and its actions over a fixed rollout, recorded when the
file was written. Run from the repository root to add a revision's files (never to overwrite: the point is the
old ones):

    .venv/bin/python tests/data/make_policy_fixtures.py   # tests/data/policies/<experiment>_<date>.pt
"""
from __future__ import annotations

import datetime
import sys
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "tests" / "data" / "policies"
SIZES = ["env=tiny", "env.num_humans=3", "model.encoder.d_model=16", "model.encoder.ffn=32", "threads=1",
         "seed=3", "run_dir=/nonexistent"]
EXPERIMENTS = {"navidiff": ["model.actor.hidden=32", "model.actor.candidates=4", "model.ph.hidden=16"],
               "navistar": []}
STEPS = 12  # rollout steps recorded


def compose_cfg(experiment: str):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[f"experiment={experiment}", *SIZES, *EXPERIMENTS[experiment]])


def rollout_actions(policy, cfg) -> torch.Tensor:
    """(envs, STEPS, 2) robot velocities (the commands as executed) of ``policy`` on the bare env of ``cfg`` (3 envs,
    seed 5; a finished episode pads with 0)."""
    from navidiff.envs.factory import make_env
    from navidiff.eval.rollout import rollout_events

    torch.manual_seed(0)
    policy.reset()
    env = make_env(cfg, batch_size=3, seed=5, transforms=False)
    return rollout_events(env, policy, max_steps=STEPS)["robot_vel"]


def main() -> None:
    from navidiff.deploy import deploy_policy_of
    from navidiff.train.loop import make_models, make_train_env

    OUT.mkdir(parents=True, exist_ok=True)
    stamp = datetime.date.today().isoformat()
    for name in EXPERIMENTS:
        path = OUT / f"{name}_{stamp}.pt"
        if path.exists():
            sys.exit(f"{path} exists: the fixtures are kept, not rewritten")
        cfg = compose_cfg(name)
        torch.manual_seed(0)
        actor, _ = make_models(cfg, make_train_env(cfg))
        policy = deploy_policy_of(actor, cfg)
        actions = rollout_actions(policy, cfg)
        policy.reset()
        torch.save({"policy": policy, "config": OmegaConf.to_container(cfg, resolve=True), "actions": actions}, path)
        print(path, f"{path.stat().st_size / 1e3:.0f} kB", tuple(actions.shape))


if __name__ == "__main__":
    main()
