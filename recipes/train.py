"""Train a planner (PPO; SAC; PPO then RLHF on PPO or SAC) on the batched crowd env, then evaluate it on the test protocol.

    python recipes/train.py experiment=navistar                 # NaviSTAR baseline, outputs/navistar/seed0
    python recipes/train.py experiment=demo                     # a few minutes on CPU, then the report
    python recipes/train.py experiment=navistar seed=1 logger=wandb
    python recipes/train.py --multirun experiment=navistar seed=0,1,2
    python recipes/train.py experiment=navidiff                 # PPO pre-training, then RLHF (PPO on the learned reward)
    python recipes/train.py -m sweep=ablation                   # NaviSTAR / +PH / +Diff / NaviDIFF x seeds

The run folder is ``run_dir`` (default ``outputs/<experiment_name>/seed<seed>``): it depends on
the command only, so rerunning a killed command resumes from its last checkpoint. It holds
``config.yaml``, ``train.csv``, ``checkpoint.pt``, ``policy.pt`` (loadable by
``recipes/evaluate.py checkpoint=...``) and the final evaluation report (``metrics.json``,
``table.md``, ...). Hydra's own files (``.hydra/``, ``train.log``) go there too unless
``hydra.run.dir`` is given. See docs/training.md.
"""
from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from navidiff.train.pipeline import run_training

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(version_base=None, config_path=CONF, config_name="config")
def main(cfg: DictConfig) -> None:
    result = run_training(cfg)
    if len(result.get("stages", [])) > 1 and (Path(result["stages"][0]["run_dir"]) / "table.md").exists():
        print("pre-training stage:\n" + (Path(result["stages"][0]["run_dir"]) / "table.md").read_text())
    run_dir = Path(result["run_dir"])
    last = result["last"]
    if result["resumed_from"] and result["resumed_from"] >= result["iterations"]:
        print(f"{run_dir}: already trained ({result['frames']} frames); "
              + ("evaluated the final policy" if "eval" in result else "nothing to do"))
    elif last:
        print(f"iteration {result['iteration']}/{result['iterations']}: {result['frames']} frames in "
              f"{result['wall_seconds']:.0f} s wall-clock ({result['fps']:.0f} frames/s of collection + update), "
              f"training success "
              f"{last.get('success_rate', float('nan')):.2f}, return {last.get('episode_return', float('nan')):.2f}")
    if result["validation"]:
        print(f"validation success {result['validation']['success_rate']:.3f} "
              f"({result['validation']['episodes']} episodes)")
    if not result["finished"]:
        print(f"stopped at iteration {result['iteration']} (train.max_iterations); "
              f"rerun the same command to continue. checkpoint: {run_dir / 'checkpoint.pt'}")
        return
    if (run_dir / "policy.pt").exists():
        print(f"policy: {run_dir / 'policy.pt'}")
    if (run_dir / "table.md").exists():
        print((run_dir / "table.md").read_text())
        print(f"report: {run_dir / 'metrics.json'}")


if __name__ == "__main__":
    # Hydra's own files (.hydra/, train.log) go into the run folder unless the command says otherwise.
    # Inserted first, not appended: after a flag with a value (--cfg job, --info config) argparse
    # would not take a trailing override as one of the positional overrides.
    if not any(a.startswith(("hydra.run.dir=", "hydra.sweep.dir=", "-m", "--multirun")) for a in sys.argv[1:]):
        sys.argv.insert(1, "hydra.run.dir=${run_dir}")
    main()
