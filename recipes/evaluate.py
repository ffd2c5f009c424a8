"""Evaluate a robot policy on the fixed test episodes (500 per setting, 5 / 10 / 15 humans).

    python recipes/evaluate.py policy=orca
    python recipes/evaluate.py policy=social_force eval.humans=[10] eval.episodes=100
    python recipes/evaluate.py --multirun policy=orca,social_force,linear
    python recipes/evaluate.py checkpoint=path/to/policy.pt      # a saved TensorDictModule
    python recipes/evaluate.py policy=orca eval.preferences=grid   # also Table P (preferences.json, table_p.md)

Writes metrics.json, table.md and episodes.csv into the Hydra run folder and prints the table; with
``eval.preferences=grid`` also every point of ``eval.preference_grid`` on the same test scenes
(navidiff.eval.preferences), printed as Table P.
"""
from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navidiff.envs.factory import apply_threads, to_env_config
from navidiff.eval.evaluate import evaluate, load_policy
from navidiff.eval.preferences import PREFERENCE_MODES, evaluate_preferences, grid_points
from navidiff.policies.factory import make_policy

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base=None, config_path=CONF, config_name="config")
def main(cfg: DictConfig) -> None:
    apply_threads(cfg)
    out = Path(HydraConfig.get().runtime.output_dir)
    env_cfg = to_env_config(cfg.env).validate()
    if cfg.eval.preferences not in PREFERENCE_MODES:
        raise ValueError(f"eval.preferences={cfg.eval.preferences!r}: allowed: {', '.join(PREFERENCE_MODES)}")
    if cfg.eval.preferences == "grid":
        grid_points(cfg.eval.preference_grid)  # bad grid values fail here, before any evaluation
    if cfg.checkpoint:
        policy, name = load_policy(cfg.checkpoint), Path(cfg.checkpoint).stem
    else:
        policy, name = make_policy(cfg.policy, env_cfg), str(cfg.policy.name)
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
