"""Env-step throughput of CrowdNavEnv: one JSON line per configuration.

    python recipes/bench_env.py --batch 1 64 1024 4096 --humans 5 10 15 \
        --human-policy orca sf --threads 1 2 --steps 200 --device cpu
    python recipes/bench_env.py --batch 64 1024 --humans 10 15 20 50 --orca-backend torch numba

``--orca-backend`` sets ``env.orca.backend`` (torch: the reference; numba: the fused CPU kernel;
auto: the default, numba on CPU); a social-force run ignores it.

Each configuration runs in a fresh subprocess (so that peak RSS and thread settings are its own).
The robot takes uniformly random actions; finished envs are reset as a collector would
(``step_and_maybe_reset``). ``env_steps_per_s`` counts env-steps summed over the batch. Nothing
here asserts a speed.
"""
from __future__ import annotations

import argparse
import itertools
import json
import resource
import subprocess
import sys
import time

from navidiff.machine import cpu_model


def run_one(batch: int, humans: int, policy: str, threads: int, steps: int, device: str,
            env_name: str, warmup: int, orca_backend: str = "auto") -> dict:
    import torch

    torch.set_num_threads(threads)
    from navidiff.envs.factory import make_env, make_env_config

    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    cfg = make_env_config([f"env={env_name}", f"env.num_humans={humans}", f"env.human_policy={policy}",
                           f"batch_size={batch}", f"device={device}", "seed=0",
                           f"env.orca.backend={orca_backend}"])
    env = make_env(cfg, transforms=False)
    gen = torch.Generator(device=device).manual_seed(1)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    td = env.reset()

    def step(td):
        td["action"] = low + (high - low) * torch.rand(low.shape if low.dim() == 2 else (batch, 2),
                                                       generator=gen, device=device, dtype=low.dtype)
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(warmup):
        td = step(td)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        td = step(td)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "bench": "env", "env": env_name, "batch": batch, "humans": humans, "human_policy": policy,
        "threads": threads, "device": device, "steps": steps,
        "orca_backend": env.sim.orca_backend if policy == "orca" else None,
        "env_steps_per_s": round(batch * steps / elapsed, 1),
        "ms_per_batched_step": round(1e3 * elapsed / steps, 3),
        "peak_rss_mb": round(peak, 1), "rss_before_env_mb": round(rss_before, 1),
        "torch": torch.__version__, "cpu": cpu_model(),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024])
    p.add_argument("--humans", type=int, nargs="+", default=[10])
    p.add_argument("--human-policy", nargs="+", default=["orca"], choices=["orca", "sf"])
    p.add_argument("--threads", type=int, nargs="+", default=[1])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--warmup", type=int, default=10)
    p.add_argument("--device", default="cpu")
    p.add_argument("--env", default="navistar", help="conf/env option")
    p.add_argument("--orca-backend", nargs="+", default=["auto"], choices=["torch", "numba", "auto"],
                   help="env.orca.backend values to compare")
    p.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.single:
        print(json.dumps(run_one(a.batch[0], a.humans[0], a.human_policy[0], a.threads[0], a.steps,
                                 a.device, a.env, a.warmup, a.orca_backend[0])), flush=True)
        return
    for b, h, pol, th, ob in itertools.product(a.batch, a.humans, a.human_policy, a.threads, a.orca_backend):
        cmd = [sys.executable, __file__, "--single", "--batch", str(b), "--humans", str(h),
               "--human-policy", pol, "--threads", str(th), "--steps", str(a.steps),
               "--warmup", str(a.warmup), "--device", a.device, "--env", a.env, "--orca-backend", ob]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            print(json.dumps({"batch": b, "humans": h, "human_policy": pol, "threads": th, "orca_backend": ob,
                              "error": out.stderr.strip().splitlines()[-1:]}), flush=True)
        else:
            print(out.stdout.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
