"""Demo job: a straight-to-goal robot on the default env; writes a trajectory PNG and metrics JSON.

    python recipes/demo.py                      # default config (env=navistar, 10 humans)
    python recipes/demo.py env.num_humans=5 demo_episodes=32

Until learned planners land this is the main job of `make demo`. Outputs go to the Hydra run
folder (``outputs/<date>/<time>/``): ``trajectory.png``, ``metrics.json``, ``config.yaml``.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from navidiff import keys
from navidiff.envs.factory import apply_threads, make_env
from navidiff.eval.render import plot_episode
from navidiff.eval.rollout import rollout_events
from navidiff.policies import make_linear_policy

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base=None, config_path=CONF, config_name="config")
def main(cfg: DictConfig) -> None:
    apply_threads(cfg)
    out = Path(HydraConfig.get().runtime.output_dir)
    episodes = int(cfg.demo_episodes)
    env = make_env(cfg, batch_size=episodes, transforms=False)
    policy = make_linear_policy(env.cfg.time_step)
    torch.manual_seed(int(cfg.seed))
    record = rollout_events(env, policy)
    metrics = {
        "policy": "linear (straight to goal)",
        "episodes": episodes,
        "humans": env.cfg.num_humans,
        "human_policy": env.cfg.human_policy,
        **{f"{name}_rate": float((record["event"] == code).float().mean())
           for code, name in enumerate(keys.EVENT_NAMES) if code != keys.EVENT_RUNNING},
        "mean_steps": float(record["steps"].float().mean()),
        "min_separation_m": float(record["d_min"].min()),
    }
    OmegaConf.save(cfg, out / "config.yaml")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    png = plot_episode(record, 0, out / "trajectory.png", title=f"demo: {keys.EVENT_NAMES[int(record['event'][0])]}")
    print(json.dumps(metrics, indent=2))
    print(f"report: {out / 'metrics.json'}\ntrajectory: {png}")


if __name__ == "__main__":
    main()
