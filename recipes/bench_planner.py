"""Latency of `Planner.act` on one CPU thread: p50 / p99 / mean per crowd size, eager and exported.

    python recipes/bench_planner.py                      # fresh navistar-size actor, 5 10 20 50 people
    python recipes/bench_planner.py --checkpoint outputs/navistar/seed0/policy.pt --people 20 --calls 2000

Prints one JSON line of machine information, then one per (people, mode). Without --checkpoint the
actor is freshly built (untrained) from ``experiment=navistar`` (+ --override): latency does not
depend on the weights. People walk at constant velocities around the robot; detections are
positions only (velocities estimated) unless --with-velocities; the Planner is reset every
--episode calls (a training episode: 200 steps).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from navidiff.machine import cpu_model


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="policy.pt or training checkpoint.pt (default: a fresh actor)")
    p.add_argument("--people", type=int, nargs="+", default=[5, 10, 20, 50], help="crowd sizes")
    p.add_argument("--calls", type=int, default=10_000, help="timed calls per crowd size and mode")
    p.add_argument("--warmup", type=int, default=200, help="untimed calls first")
    p.add_argument("--episode", type=int, default=200, help="calls between Planner.reset()")
    p.add_argument("--modes", nargs="+", choices=("eager", "exported"), default=["eager", "exported"])
    p.add_argument("--with-velocities", action="store_true", help="detections carry velocities (no estimate)")
    p.add_argument("--override", nargs="*", default=[], help="config overrides of the fresh actor")
    p.add_argument("--seed", type=int, default=0)
    return p.parse_args()


def machine() -> dict:
    return {"machine": platform.platform(), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "torch": torch.__version__, "threads": torch.get_num_threads(),
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def make_planner(args: argparse.Namespace):
    from navidiff.deploy import deploy_policy_of
    from navidiff.deploy.planner import Planner

    if args.checkpoint:
        return Planner.from_checkpoint(args.checkpoint), "checkpoint"
    from omegaconf import OmegaConf

    from navidiff.envs.factory import make_env_config
    from navidiff.train.loop import make_models, make_train_env

    cfg = make_env_config(["experiment=navistar", *args.override, "algo.num_envs=1"])
    torch.manual_seed(args.seed)
    actor, _ = make_models(cfg, make_train_env(cfg))
    policy = deploy_policy_of(actor, cfg)
    return Planner(policy, OmegaConf.to_container(cfg, resolve=True)), str(cfg.experiment_name)


def bench(planner, people: int, args: argparse.Namespace) -> dict:
    gen = np.random.default_rng(args.seed + people)
    dt = planner.settings.time_step
    pos, vel = gen.uniform(-5.0, 5.0, (people, 2)), gen.uniform(-1.0, 1.0, (people, 2))
    robot, goal = np.array([-4.0, 0.0]), (4.0, 0.0)
    times = np.empty(args.calls)
    for i in range(args.warmup + args.calls):
        if i % args.episode == 0:
            planner.reset()
            robot = np.array([-4.0, 0.0])
        det = np.concatenate([pos, vel], 1) if args.with_velocities else pos
        t0 = time.perf_counter_ns()
        vx, vy = planner.act((robot[0], robot[1], 0.0, 0.0), det, goal)
        t1 = time.perf_counter_ns()
        if i >= args.warmup:
            times[i - args.warmup] = (t1 - t0) * 1e-6
        robot = robot + dt * np.array([vx, vy])
        pos = pos + dt * vel
        vel = np.where(np.abs(pos) > 6.0, -vel, vel)  # people stay around the robot
    return {"p50_ms": round(float(np.percentile(times, 50)), 4), "p99_ms": round(float(np.percentile(times, 99)), 4),
            "mean_ms": round(float(times.mean()), 4), "max_ms": round(float(times.max()), 4)}


def main() -> None:
    args = parse_args()
    torch.set_num_threads(1)
    print(json.dumps(machine()), flush=True)
    eager, name = make_planner(args)
    planners = {"eager": eager}
    if "exported" in args.modes:
        from navidiff.deploy.export import ExportError
        from navidiff.deploy.planner import Planner

        with tempfile.TemporaryDirectory() as tmp:
            try:
                planners["exported"] = Planner.from_exported(eager.export(Path(tmp) / "policy.pt2"))
            except ExportError as e:  # port-Hamiltonian policies: eager only
                print(json.dumps({"policy": name, "mode": "exported", "error": str(e)}), flush=True)
    for people in args.people:
        for mode in (m for m in args.modes if m in planners):
            row = {"policy": name, "mode": mode, "people": people, "slots": eager.slots, "history": eager.history,
                   "calls": args.calls, "threads": torch.get_num_threads(), "velocities": args.with_velocities}
            print(json.dumps({**row, **bench(planners[mode], people, args)}), flush=True)


if __name__ == "__main__":
    main()
