"""Issue 15: how far the 500 validation episodes and the 500 test episodes agree on a fine-tuned policy's success
against the PPO stage's, at 10 humans. Per seed and run: the success of the PPO stage's policy and of the run's
tested policy on the validation episodes (the stage's own stream) at the episodes' drawn preferences (what
validation scores) and at eval.test_preference (what Table I tests), and on the test episodes from the runs'
episodes.csv: both successes, the episodes only one of them succeeds on, and the exact two-sided McNemar p-value
of that split (the test scenes are the same for both policies).

    python runs/issue15/val_vs_test.py RUN_NAME [seeds...]    (RUN_NAME under outputs/issue15/rlhf_ppo, e.g. ppo_residual)
"""
import csv
import json
import math
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from navidiff.eval.evaluate import load_policy, with_preference
from navidiff.train.loop import validate

O = Path("outputs/issue15")


def mcnemar(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value of b vs c discordant pairs."""
    n = b + c
    return 1.0 if n == 0 else min(1.0, 2 * sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2 ** n)


def test_success(path: Path) -> dict[str, bool]:
    with path.open() as f:
        return {r["episode"]: r["success"] == "True" for r in csv.DictReader(f) if r["humans"] == "10"}


def main() -> None:
    torch.set_num_threads(1)
    name, seeds = sys.argv[1], sys.argv[2:] or ["0", "1", "2"]
    print("| seed | run | tested | val success, drawn prefs (PPO / run) | val success, test preference (PPO / run) | "
          "test success (PPO / run) | test episodes only PPO / only run succeeds | McNemar p |")
    print("|---" * 8 + "|")
    for s in seeds:
        run, pre = O / "rlhf_ppo" / name / f"seed{s}", O / "accept/navidiff" / f"seed{s}" / "pretrain"
        cfg = OmegaConf.load(run / "config.yaml")
        tested = json.loads((run / "metrics.json").read_text())["tested"].split()[0]
        policies = [load_policy(pre / "policy.pt"), load_policy(run / tested)]
        drawn = [validate(p, cfg, 500)["success_rate"] for p in policies]
        fixed = [validate(p, with_preference(cfg, cfg.eval.test_preference), 500)["success_rate"] for p in policies]
        a, b = test_success(pre / "episodes.csv"), test_success(run / "episodes.csv")
        only_a = sum(a[k] and not b[k] for k in a)
        only_b = sum(b[k] and not a[k] for k in a)
        ta, tb = sum(a.values()) / len(a), sum(b.values()) / len(b)
        print(f"| {s} | {name} | {tested} | {100 * drawn[0]:.1f} / {100 * drawn[1]:.1f} | {100 * fixed[0]:.1f} / "
              f"{100 * fixed[1]:.1f} | {100 * ta:.1f} / {100 * tb:.1f} | {only_a} / {only_b} | "
              f"{mcnemar(only_a, only_b):.2f} |", flush=True)


if __name__ == "__main__":
    main()
