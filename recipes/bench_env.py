"""Env-step throughput of CrowdNavEnv: one JSON line per configuration.

    python recipes/bench_env.py --batch 1 64 1024 4096 --humans 5 10 15 \
        --human-policy orca sf --threads 1 2 --steps 200 --device cpu
    python recipes/bench_env.py --batch 64 1024 --humans 10 15 20 50 --orca-backend torch numba

``--orca-backend`` sets ``env.orca.backend`` (torch: the reference; numba: the fused CPU kernel;
auto: the env's default, numba on CPU); the default ``auto torch`` prints the env's figure and the
torch path's, one line each; a social-force configuration runs once. ``--override`` passes Hydra
overrides to the env config (e.g. ``env.circle_radius=12`` for 50 humans). ``--rvo2`` adds, per
ORCA configuration, C++ RVO2 (``pyrvo``, a dev dependency) stepping the humans of the same scenes
from Python: one RVO2 simulator holding every env's agents (envs 1 km apart, so they never
interact), each step the preferred velocities set and the new positions read back, goal changes
left out, so only the crowd step is timed (``rvo2_scene_steps_per_s``: env-steps / s, as the env's figure);
on by default when pyrvo is installed (``--no-rvo2`` skips it), on the first backend's line.

Each configuration runs in a fresh subprocess (so that peak RSS and thread settings are its own).
The robot takes uniformly random actions; finished envs are reset as a collector would
(``step_and_maybe_reset``). ``env_steps_per_s`` counts env-steps summed over the batch. Nothing
here asserts a speed.
"""
from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import resource
import subprocess
import sys
import time

from navidiff.machine import cpu_model


def rvo2_steps_per_s(env, steps: int) -> float:
    """C++ RVO2 (pyrvo) stepping the env's current crowds: env-steps / s over ``steps`` steps."""
    import numpy as np
    import pyrvo

    s, o = env.sim.state, env.sim.cfg.orca
    pos, vel, goal = (t.detach().cpu().double().numpy() for t in (s.pos, s.vel, s.goal))
    radius = (s.radius + o.radius_inflation + o.safety_space).cpu().double().numpy()
    vmax, real = s.v_pref.cpu().double().numpy(), (s.mask & ~s.is_static).cpu().numpy()
    b, n = real.shape
    neighbours = n if o.max_neighbors < 0 else o.max_neighbors
    sim = pyrvo.RVOSimulator(env.sim.dt, o.neighbor_dist, neighbours, o.time_horizon, o.time_horizon_obst, 0.3, 1.0)
    offset = 1000.0 * np.arange(b)[:, None]  # envs 1 km apart: no agent of one env sees another's
    ids = []
    for e in range(b):
        for i in np.flatnonzero(s.mask[e].cpu().numpy()):
            sim.add_agent((float(pos[e, i, 0] + offset[e, 0]), float(pos[e, i, 1])), o.neighbor_dist, neighbours,
                          o.time_horizon, o.time_horizon_obst, float(radius[e, i]), float(vmax[e, i]),
                          (float(vel[e, i, 0]), float(vel[e, i, 1])))
            ids.append((e, i))
    gx = np.array([goal[e, i, 0] + offset[e, 0] for e, i in ids])
    gy = np.array([goal[e, i, 1] for e, i in ids])
    moving = np.array([bool(real[e, i]) for e, i in ids])
    t0 = time.perf_counter()
    for _ in range(steps):
        for k in range(len(ids)):  # the preferred velocity d / max(|d|, 1) towards each goal, as the env
            p = sim.get_agent_position(k)
            px, py = (p.x(), p.y()) if callable(p.x) else (p.x, p.y)
            dx, dy = gx[k] - px, gy[k] - py
            norm = max((dx * dx + dy * dy) ** 0.5, 1.0) if moving[k] else float("inf")
            sim.set_agent_pref_velocity(k, (dx / norm, dy / norm))
        sim.do_step()
    return b * steps / (time.perf_counter() - t0)


def run_one(batch: int, humans: int, policy: str, threads: int, steps: int, device: str,
            env_name: str, warmup: int, orca_backend: str = "auto", overrides: list[str] | None = None,
            rvo2: bool = False) -> dict:
    import torch

    torch.set_num_threads(threads)
    from navidiff.envs.factory import make_env, make_env_config

    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    cfg = make_env_config([f"env={env_name}", f"env.num_humans={humans}", f"env.human_policy={policy}",
                           f"batch_size={batch}", f"device={device}", "seed=0",
                           f"env.orca.backend={orca_backend}", *(overrides or [])])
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
    extra = {"rvo2_scene_steps_per_s": round(rvo2_steps_per_s(env, steps), 1)} if rvo2 and policy == "orca" else {}
    return {
        "bench": "env", "env": env_name, "batch": batch, "humans": humans, "human_policy": policy,
        "threads": threads, "device": device, "steps": steps,
        "orca_backend": env.sim.orca_backend if policy == "orca" else None,
        "env_steps_per_s": round(batch * steps / elapsed, 1),
        "ms_per_batched_step": round(1e3 * elapsed / steps, 3),
        "peak_rss_mb": round(peak, 1), "rss_before_env_mb": round(rss_before, 1),
        "torch": torch.__version__, "cpu": cpu_model(), **({"overrides": overrides} if overrides else {}), **extra,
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
    p.add_argument("--orca-backend", nargs="+", default=["auto", "torch"], choices=["torch", "numba", "auto"],
                   help="env.orca.backend values to compare (default: the env's own choice and the torch reference)")
    p.add_argument("--override", nargs="*", default=[], help="Hydra overrides of the env config")
    p.add_argument("--rvo2", action=argparse.BooleanOptionalAction, default=None,
                   help="also time C++ RVO2 (pyrvo) on the same crowds, on each ORCA configuration's first backend "
                        "(default: when pyrvo is installed)")
    p.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.single:
        print(json.dumps(run_one(a.batch[0], a.humans[0], a.human_policy[0], a.threads[0], a.steps,
                                 a.device, a.env, a.warmup, a.orca_backend[0], a.override, a.rvo2)), flush=True)
        return
    if a.rvo2 is None:
        a.rvo2 = importlib.util.find_spec("pyrvo") is not None
    for b, h, pol, th, ob in itertools.product(a.batch, a.humans, a.human_policy, a.threads, a.orca_backend):
        first = ob == a.orca_backend[0]
        if pol != "orca" and not first:
            continue  # social force has no ORCA backend: one row
        cmd = [sys.executable, __file__, "--single", "--batch", str(b), "--humans", str(h),
               "--human-policy", pol, "--threads", str(th), "--steps", str(a.steps),
               "--warmup", str(a.warmup), "--device", a.device, "--env", a.env, "--orca-backend", ob,
               *(["--override", *a.override] if a.override else []), *(["--rvo2"] if a.rvo2 and first else [])]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            print(json.dumps({"batch": b, "humans": h, "human_policy": pol, "threads": th, "orca_backend": ob,
                              "error": out.stderr.strip().splitlines()[-1:]}), flush=True)
        else:
            print(out.stdout.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
