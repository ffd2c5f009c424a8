"""Actor inference cost per batch (deterministic action, no_grad), one JSON line per experiment.

    python recipes/bench_inference.py                                   # the four ablation rows, B = 1024
    python recipes/bench_inference.py --experiments navistar navidiff --batch 256 1024 --threads 1 2

For each experiment and batch size it builds the env and the actor exactly as training does
(`make_train_env` / `make_models` on the experiment's config; weights do not change the cost),
resets a batch of ``--batch`` envs at ``--humans`` humans and times ``--repeats`` forward passes of
the actor in deterministic mode under ``torch.no_grad()`` (the port-Hamiltonian stage re-enables
grad internally). It prints median and p90 milliseconds per batch and per env. Never asserts a speed.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import torch

from navidiff.machine import cpu_model


def bench(experiment: str, batch: int, humans: int, threads: int, repeats: int) -> dict:
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from navidiff.envs.factory import make_env_config
    from navidiff.train.loop import make_models, make_train_env

    torch.set_num_threads(threads)
    cfg = make_env_config([f"experiment={experiment}", f"algo.num_envs={batch}", f"env.num_humans={humans}",
                           f"threads={threads}"])
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    actor.eval()
    td = env.reset()
    times = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for i in range(repeats + 1):
            t = time.perf_counter()
            actor(td.clone(False))
            if i:  # the first call warms up
                times.append(time.perf_counter() - t)
    times.sort()
    med = statistics.median(times) * 1e3
    return {"experiment": experiment, "batch": batch, "humans": humans, "threads": threads, "repeats": repeats,
            "ms_per_batch_median": round(med, 2), "ms_per_batch_p90": round(times[math.ceil(0.9 * len(times)) - 1] * 1e3, 2),  # nearest rank
            "us_per_env": round(med * 1e3 / batch, 2), "torch": torch.__version__, "cpu": cpu_model()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiments", nargs="+", default=["navistar", "navistar_ph", "navistar_diff", "navidiff"])
    p.add_argument("--batch", type=int, nargs="+", default=[1024], help="envs per forward pass")
    p.add_argument("--humans", type=int, default=10, help="env.num_humans")
    p.add_argument("--threads", type=int, nargs="+", default=[1], help="torch intra-op threads")
    p.add_argument("--repeats", type=int, default=10, help="timed forward passes")
    args = p.parse_args()
    for exp in args.experiments:
        for b in args.batch:
            for t in args.threads:
                print(json.dumps(bench(exp, b, args.humans, t, args.repeats)), flush=True)


if __name__ == "__main__":
    main()
