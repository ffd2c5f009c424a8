"""Value-learning throughput (``algo=value``: CrowdNav's CADRL / SARL / RGL training), one JSON line per configuration.

    python recipes/bench_value.py                                          # sarl_value at 10 humans, 1 and 2 threads
    python recipes/bench_value.py --experiment cadrl_value rgl_value --threads 1
    python recipes/bench_value.py --override env=crowdnav env.num_humans=5  # CrowdNav's setting

Each (experiment, threads) runs in its own subprocess (fresh torch thread pool): it builds the learner as ``run_value``
does (with ``algo.rl_target=mc algo.store_timeouts=true``, the sweep's, unless overridden), steps ``--fill``
collection-only iterations (``train_batches=0``) so that the memory holds RL rows, then times ``--iterations``
collection-only iterations and ``--batches`` SGD batches of ``algo.batch_size``. The line gives seconds per
collected episode and per SGD batch, and the RL phase of one whole run projected from them (``train_episodes``
episodes, ``train_batches`` batches per episode; the imitation stage and validation not included): the figure that
says whether a run fits a session. It never asserts a speed (design.md section 7).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from navidiff.machine import cpu_model

REPO = Path(__file__).resolve().parents[1]
SWEEP = {  # runs/issue16/value_runs.sh's targets: Monte-Carlo with stored timeouts, RGL its code's TD
    "rgl_value": ["algo.rl_target=td", "algo.store_timeouts=false"],
}
SWEEP_DEFAULT = ["algo.rl_target=mc", "algo.store_timeouts=true"]


def worker(args: argparse.Namespace) -> dict:
    """One configuration in this process; returns the JSON record."""
    import torch

    from navidiff.envs.factory import apply_threads, make_env_config
    from navidiff.objectives.value import fit_batches
    from navidiff.train.value import make_value_learner, training_config

    experiment, threads = args.experiment[0], args.threads[0]  # one of each in a worker
    cfg = make_env_config([f"experiment={experiment}", f"threads={threads}", *SWEEP.get(experiment, SWEEP_DEFAULT), *args.override])
    apply_threads(cfg)
    cfg = training_config(cfg)
    algo = cfg.algo
    learner = make_value_learner(cfg)
    n_ep, per_ep_batches = int(algo.train_episodes), int(algo.train_batches) / int(algo.sample_episodes)
    learner.cfg.algo.train_batches = 0  # collection only; the SGD batches are timed on their own below
    state = {"iteration": 0, "frames": 0, "episodes": 0, "updates": 0}
    for _ in range(args.fill):
        learner.iteration(state)
    if len(learner.memory) < int(algo.batch_size):
        raise SystemExit(f"--fill {args.fill}: the memory holds {len(learner.memory)} rows after the fill, fewer than "
                         f"algo.batch_size={algo.batch_size}; give a larger --fill")
    episodes0, t = state["episodes"], time.perf_counter()
    for _ in range(args.iterations):
        learner.iteration(state)
    t_collect, episodes = time.perf_counter() - t, state["episodes"] - episodes0
    fit_batches(learner.net, learner.optim, learner.memory, 5, int(algo.batch_size), learner.gen)  # warm-up
    t = time.perf_counter()
    fit_batches(learner.net, learner.optim, learner.memory, args.batches, int(algo.batch_size), learner.gen)
    t_batch = (time.perf_counter() - t) / args.batches
    per_episode = t_collect / max(episodes, 1)
    return {
        "experiment": experiment, "threads": int(cfg.threads), "humans": int(cfg.env.num_humans),
        "num_envs": int(algo.num_envs), "batch_size": int(algo.batch_size),
        "collect_s_per_episode": round(per_episode, 5), "batch_ms": round(1000 * t_batch, 3),
        "projected_rl_collect_s": round(n_ep * per_episode), "projected_rl_sgd_s": round(n_ep * per_ep_batches * t_batch),
        "projected_rl_s": round(n_ep * (per_episode + per_ep_batches * t_batch)),
        "episodes_timed": episodes, "batches_timed": args.batches, "memory_rows": len(learner.memory),
        "torch": torch.__version__, "cpu": cpu_model(), "overrides": list(args.override),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", nargs="+", default=["sarl_value"], help="conf/experiment/<name>.yaml (algo=value)")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch intra-op thread counts")
    p.add_argument("--fill", type=int, default=2, help="untimed collection iterations that fill the memory first")
    p.add_argument("--iterations", type=int, default=2, help="timed collection-only iterations")
    p.add_argument("--batches", type=int, default=300, help="timed SGD batches")
    p.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides, e.g. env.num_humans=5")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    for name, value in (("--fill", args.fill), ("--iterations", args.iterations), ("--batches", args.batches)):
        if value < 1:
            p.error(f"{name}={value}: must be a positive integer")
    if args.worker:
        print(json.dumps(worker(args)))
        return
    for experiment in args.experiment:
        for threads in args.threads:
            cmd = [sys.executable, __file__, "--worker", "--experiment", experiment, "--threads", str(threads),
                   "--fill", str(args.fill), "--iterations", str(args.iterations), "--batches", str(args.batches)]
            if args.override:
                cmd += ["--override", *args.override]
            out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
            if out.returncode != 0:
                print(json.dumps({"experiment": experiment, "threads": threads, "error": out.stderr.strip()[-2000:]}))
                continue
            print(out.stdout.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
