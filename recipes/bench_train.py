"""Training throughput (collection + PPO update) of an experiment, one JSON line per configuration.

    python recipes/bench_train.py                                   # experiment=navistar, a few sizes
    python recipes/bench_train.py --num-envs 16 64 256 --threads 1 2 --iterations 3
    python recipes/bench_train.py --experiment demo --override env.num_humans=5

Each (num_envs, threads) runs in its own subprocess (fresh torch thread pool, honest peak RSS): it
builds env, actor, critic, loss and collector exactly as ``run_ppo`` does, runs ``--warmup``
untimed iterations and ``--iterations`` timed ones, and prints frames/s of collection, of the
update and of both together. It never asserts a speed (design.md section 7).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

from navidiff.machine import cpu_model

REPO = Path(__file__).resolve().parents[1]


def worker(args: argparse.Namespace) -> dict:
    """One configuration in this process; returns the JSON record."""
    import torch

    from navidiff.envs.factory import make_env_config
    from navidiff.models.factory import make_eps_aux_loss
    from navidiff.objectives.ppo import frames_per_batch
    from navidiff.train.on_policy import make_collector, make_loss, make_models, make_optimizer, make_train_env, update

    overrides = [f"experiment={args.experiment}", f"algo.num_envs={args.num_envs}", f"threads={args.threads}"]
    if args.rollout_steps:
        overrides.append(f"algo.rollout_steps={args.rollout_steps}")
    overrides += args.override
    cfg = make_env_config(overrides)
    torch.set_num_threads(int(cfg.threads))
    torch.manual_seed(int(cfg.seed))
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    optim = make_optimizer(cfg.algo, loss)
    aux = make_eps_aux_loss(actor)
    fpb = frames_per_batch(cfg.algo)
    n = args.warmup + args.iterations
    collector = make_collector(env, actor, cfg.algo, n * fpb)
    gen = torch.Generator().manual_seed(0)
    t_col = t_upd = 0.0
    t = time.perf_counter()
    for i, batch in enumerate(collector):
        t1 = time.perf_counter()
        update(batch, loss, gae, optim, cfg.algo, gen, aux)
        t2 = time.perf_counter()
        if i >= args.warmup:
            t_col, t_upd = t_col + t1 - t, t_upd + t2 - t1
        t = time.perf_counter()
    collector.shutdown()
    frames = args.iterations * fpb
    return {
        "experiment": args.experiment, "num_envs": int(cfg.algo.num_envs), "rollout_steps": int(cfg.algo.rollout_steps),
        "frames_per_batch": fpb, "iterations": args.iterations, "threads": int(cfg.threads),
        "humans": int(cfg.env.num_humans), "human_policy": str(cfg.env.human_policy),
        "encoder": str(cfg.model.encoder._target_).rsplit(".", 1)[-1], "device": str(cfg.device),
        "collect_frames_per_s": round(frames / t_col, 1), "update_frames_per_s": round(frames / t_upd, 1),
        "train_frames_per_s": round(frames / (t_col + t_upd), 1), "seconds": round(t_col + t_upd, 3),
        "torch": torch.__version__, "cpu": cpu_model(),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "overrides": list(args.override),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", default="navistar", help="conf/experiment/<name>.yaml")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64, 256], help="env batch sizes (algo.num_envs)")
    p.add_argument("--threads", type=int, nargs="+", default=[1], help="torch intra-op thread counts")
    p.add_argument("--rollout-steps", type=int, default=None, help="algo.rollout_steps (default: the experiment's)")
    p.add_argument("--iterations", type=int, default=2, help="timed iterations")
    p.add_argument("--warmup", type=int, default=1, help="untimed iterations first")
    p.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides, e.g. env.num_humans=5")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        args.num_envs, args.threads = args.num_envs[0], args.threads[0]
        print(json.dumps(worker(args)), flush=True)
        return
    for b in args.num_envs:
        for t in args.threads:
            cmd = [sys.executable, __file__, "--worker", "--experiment", args.experiment, "--num-envs", str(b),
                   "--threads", str(t), "--iterations", str(args.iterations), "--warmup", str(args.warmup)]
            if args.rollout_steps:
                cmd += ["--rollout-steps", str(args.rollout_steps)]
            if args.override:
                cmd += ["--override", *args.override]
            out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
            if out.returncode != 0:
                print(json.dumps({"num_envs": b, "threads": t, "error": out.stderr.strip()[-2000:]}), flush=True)
                continue
            print(out.stdout.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
