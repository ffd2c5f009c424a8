"""Serve the preference-labelling page for a label store.

    python recipes/label.py --store outputs/labels.sqlite                      # label its queries
    python recipes/label.py --store /tmp/demo.sqlite --make-demo-queries 10   # demo queries first
    python recipes/label.py --store labels.sqlite --host 0.0.0.0 --port 9000  # reachable from the LAN

Prints the page's URL and serves until Ctrl-C. Each answer is a row of the store's labels with
teacher "human:<annotator>" (pref 0.0 = left better, 1.0 = right better, 0.5 = equal; skips are
kept with pref NULL). See docs/labelling.md.
"""
from __future__ import annotations

import argparse
import os
import sys

import torch
from tensordict import TensorDict

from navidiff import keys
from navidiff.rlhf.label_server import serve

HORIZON = 20  # steps per segment (5 s at 0.25 s)


def demo_segments(count: int, horizon: int = HORIZON, envs: int = 6, steps: int = 40, seed: int = 0) -> TensorDict:
    """``count`` segments (count, horizon) from the tiny env with a noisy straight-line robot.

    Env ``i`` adds Gaussian noise of ``0.6 * i / (envs - 1) * v_pref`` to the straight-to-goal command,
    so the segments range from clean crossings to wandering and collisions.
    """
    from navidiff.envs import make_env, make_env_config
    from navidiff.policies.linear import straight_to_goal
    from navidiff.rlhf.segments import episodes_from_rollout, sample_segments

    env = make_env(make_env_config(["env=tiny", f"batch_size={envs}", f"seed={seed}"]), transforms=False)
    gen = torch.Generator().manual_seed(seed)
    scale = torch.linspace(0.0, 0.6, envs).unsqueeze(-1)
    dt = env.cfg.time_step

    def policy(td):
        state = td[keys.ROBOT_STATE]
        noise = torch.randn(state.shape[0], 2, generator=gen, dtype=state.dtype) * scale.to(state.dtype)
        td[keys.ACTION] = straight_to_goal(state, dt) + noise * state[:, 7:8]
        return td

    with torch.no_grad():
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    return sample_segments(episodes_from_rollout(rollout), horizon, count, gen, max_tail_pad=horizon // 2)


def add_demo_queries(store, n: int, seed: int = 0) -> list[int]:
    """Adds ``n`` queries, each a pair of fresh demo segments; returns the query ids."""
    segs = demo_segments(2 * n, seed=seed)
    ids = store.add_segments(segs)
    return [store.add_query(ids[2 * i], ids[2 * i + 1], method="uniform") for i in range(n)]


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--store", required=True, help="SQLite label store (created if missing)")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to bind (default 127.0.0.1; the page has no login, bind others with care)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    p.add_argument("--make-demo-queries", type=int, default=0, metavar="N",
                   help="first add N queries from short tiny-env rollouts of a straight-line robot")
    p.add_argument("--annotator-default", default="anonymous",
                   help="annotator name used when the page sends none (default anonymous)")
    p.add_argument("--seed", type=int, default=0, help="seed of the demo rollouts")
    p.add_argument("--quiet", action="store_true", help="do not log requests")
    args = p.parse_args(argv)
    if args.make_demo_queries < 0:
        p.error(f"--make-demo-queries={args.make_demo_queries}: expected N >= 0")
    if not 0 <= args.port <= 65535:
        p.error(f"--port={args.port}: expected 0..65535")
    return args


def main(argv: list[str] | None = None) -> None:
    from navidiff.rlhf.label_store import LabelStore

    args = parse_args(argv)
    parent = os.path.dirname(os.path.abspath(args.store))
    os.makedirs(parent, exist_ok=True)
    with LabelStore(args.store) as store:
        if args.make_demo_queries:
            qids = add_demo_queries(store, args.make_demo_queries, seed=args.seed)
            print(f"added {len(qids)} demo queries to {args.store}", flush=True)
        serve(store, host=args.host, port=args.port, annotator_default=args.annotator_default,
              verbose=not args.quiet)


if __name__ == "__main__":
    main(sys.argv[1:])
