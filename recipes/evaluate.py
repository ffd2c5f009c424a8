"""Evaluate a robot policy on the fixed test episodes (500 per setting, 5 / 10 / 15 humans).

    python recipes/evaluate.py policy=orca
    python recipes/evaluate.py policy=social_force eval.humans=[10] eval.episodes=100
    python recipes/evaluate.py --multirun policy=orca,social_force,linear
    python recipes/evaluate.py checkpoint=path/to/policy.pt      # a saved TensorDictModule
    python recipes/evaluate.py checkpoint=outputs/navistar/seed1/policy.pt seed=1   # seed: how reports merge seeds
    python recipes/evaluate.py policy=orca eval.preferences=grid   # also Table P (preferences.json, table_p.md)

Writes metrics.json, table.md and episodes.csv into the Hydra run folder and prints the table; with
``eval.preferences=grid`` also every point of ``eval.preference_grid`` on the same test scenes
(navidiff.eval.preferences), printed as Table P.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navidiff.envs.factory import apply_threads, to_env_config
from navidiff.eval.evaluate import check_policy_config, evaluate, load_policy_and_config, recap_config
from navidiff.eval.config_check import check_eval_config
from navidiff.eval.preferences import evaluate_preferences
from navidiff.policies.factory import make_policy

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base=None, config_path=CONF, config_name="config")
def main(cfg: DictConfig) -> None:
    apply_threads(cfg)
    out = Path(HydraConfig.get().runtime.output_dir)
    env_cfg = to_env_config(cfg.env).validate()
    check_eval_config(cfg)  # every eval.* field (the grid's too) fails here, before any evaluation
    if cfg.checkpoint:
        policy, trained = load_policy_and_config(cfg.checkpoint)
        # a run's policy.pt is named after its experiment (as in Table I), a bare module after its file
        name = str((trained or {}).get("experiment_name") or Path(cfg.checkpoint).stem)
        for line in check_policy_config(trained, cfg, str(cfg.checkpoint)):  # raises unless allowed
            warnings.warn(f"eval.allow_config_mismatch=true: {line}", stacklevel=1)
        policy, name = recap_config(policy, cfg, name, str(cfg.checkpoint))
    else:
        # the preference-reading variant of a robot is its own row in the reports, and so is the ORCA robot
        # with CrowdNav's margin (0) where the env's default gives it the humans' (NaviSTAR's 0.25 m)
        policy = make_policy(cfg.policy, env_cfg)
        name = str(cfg.policy.name) + ("_pref" if cfg.policy.get("use_preference", False) else "")
        if cfg.policy.name == "orca" and float(cfg.policy.safety_space) != float(env_cfg.orca.safety_space):
            name += f"_margin{float(cfg.policy.safety_space):g}"
    OmegaConf.save(cfg, out / "config.yaml")
    result = evaluate(policy, cfg, out, policy_name=name)
    print((out / "table.md").read_text())
    print(f"evaluated in {result['seconds']:.1f} s\nreport: {out / 'metrics.json'}")
    if cfg.eval.preferences == "grid":
        grid = evaluate_preferences(policy, cfg, out, policy_name=name)
        print((out / "table_p.md").read_text())
        print(f"preference grid in {grid['seconds']:.1f} s\nreport: {out / 'preferences.json'}")


if __name__ == "__main__":
    main()
