"""How well 300 labels teach the reward model, per query scheme and teacher, without training SAC.

    python recipes/query_study.py --checkpoint outputs/navidiff/seed0/pretrain/checkpoint.pt \
        --variant base= --variant h50=algo.segment_length=50 --variant mistake=algo.teacher=mistake

The actor of ``--checkpoint`` (a PPO stage of ``experiment=navidiff``) collects ``algo.total_frames``
frames once, in ``algo.frames_per_batch`` batches with SAC's sampling, exactly as the RLHF stage's
first policy does (cached in ``--out``/rollout.pt). Each variant (``name=override override ...``, Hydra
overrides on top of ``experiment=navidiff``) then replays those batches through a fresh
`PreferenceFeedback` on the RLHF stage's schedule (``seed_frames``, ``num_interact``, ``max_feedback``):
the same queries, teacher, label store and reward-model fits as a run, but with the policy held fixed.
After the last round it reports the learned reward's agreement with the oracle on ``--pairs`` fresh
pairs drawn as uniform queries are (`PreferenceFeedback.agreements`), the env reward's alone on the
same pairs (the bar the labels must clear), and the share of labels the teacher got right. One JSON line per variant and study seed; ``--out``/query_study.md is the table.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs.utils import ExplorationType

from navidiff import keys
from navidiff.envs.factory import apply_threads, conf_dir
from navidiff.train.checkpoint import warm_start
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.rlhf import PreferenceFeedback, window_keys


STUDY = ["experiment=navidiff", "algo=rlhf", "algo.num_envs=32", "algo.total_frames=32000"]  # issue 15's SAC-stage rollout


def _cfg(overrides: list[str]):
    """experiment=navidiff's feedback fields on the SAC stage's collection (32 envs, 320-frame batches, 32k frames:
    the rollout docs/training.md's query-study table was measured on), then ``overrides``."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        return compose(config_name="config", overrides=[*STUDY, *overrides])


def collect(checkpoint: str, overrides: list[str], cache: Path) -> list:
    """The batches the checkpoint's actor collects (cached: same checkpoint and overrides, same file)."""
    if cache.exists():
        data = torch.load(cache, weights_only=False)
        if data["checkpoint"] == checkpoint and data["overrides"] == overrides:
            return data["batches"]
    cfg = _cfg(overrides)
    apply_threads(cfg)
    torch.manual_seed(int(cfg.seed))
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    warm_start(checkpoint, {"actor": actor})
    algo = cfg.algo
    collector = Collector(env, actor, frames_per_batch=int(algo.frames_per_batch), total_frames=int(algo.total_frames),
                          exploration_type=ExplorationType.RANDOM, auto_register_policy_transforms=False)  # as run_sac
    batches = [b.select(*window_keys()).clone() for b in collector]
    collector.shutdown()
    tmp = cache.with_suffix(".tmp")
    torch.save({"checkpoint": checkpoint, "overrides": overrides, "batches": batches}, tmp)
    tmp.replace(cache)
    return batches


def study(batches: list, overrides: list[str], pairs: int, workdir: Path) -> dict:
    """Replays ``batches`` through a fresh `PreferenceFeedback` with ``overrides``; its last-round figures."""
    cfg = _cfg([*overrides, f"algo.label_store={workdir / 'labels.sqlite'}", f"run_dir={workdir}"])
    feedback = PreferenceFeedback(cfg)
    buffer = ReplayBuffer(storage=LazyTensorStorage(max(1, sum(b.numel() for b in batches))), batch_size=1)
    frames, rounds = 0, []
    for batch in batches:
        b = feedback.on_batch(batch.clone())
        buffer.extend(b.reshape(-1).select(*window_keys(), (keys.NEXT, keys.ENV_REWARD)))
        frames += b.numel()
        stats = feedback.maybe_update(frames, buffer)
        if stats:
            rounds.append(stats)
    agree, env_only = feedback.agreements(pairs=pairs)
    teacher_right = feedback.teacher_accuracy()
    feedback.store.close()
    last = rounds[-1] if rounds else {}
    return {"labels": int(last.get("rlhf_labels", 0)), "rounds": len(rounds), "oracle_agreement": agree,
            "env_agreement": env_only,
            "teacher_accuracy": teacher_right, "reward_val_acc": last.get("rlhf_reward_val_acc", math.nan),
            "success_share": sum(r["rlhf_success_share"] for r in rounds) / max(1, len(rounds)),
            "collision_share": sum(r["rlhf_collision_share"] for r in rounds) / max(1, len(rounds))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="a PPO-stage checkpoint.pt of experiment=navidiff")
    ap.add_argument("--variant", action="append", default=[], help="name=override override ... (repeatable)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="study seeds (queries, labels, fits)")
    ap.add_argument("--pairs", type=int, default=1000, help="fresh pairs for the oracle agreement")
    ap.add_argument("--collect", default="", help="overrides of the collection run (e.g. 'seed=1')")
    ap.add_argument("--out", default="outputs/query_study", help="folder for rollout.pt and query_study.md")
    args = ap.parse_args()
    if not Path(args.checkpoint).is_file():
        raise SystemExit(f"--checkpoint={args.checkpoint!r}: no such file (a checkpoint.pt of a PPO stage)")
    variants = []
    for v in args.variant or ["base="]:
        name, sep, rest = v.partition("=")
        if not sep or not name:
            raise SystemExit(f"--variant={v!r}: expected name=override override ... (e.g. 'h50=algo.segment_length=50')")
        variants.append((name, shlex.split(rest)))
    if args.pairs < 1:
        raise SystemExit(f"--pairs={args.pairs}: must be >= 1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    coll = shlex.split(args.collect)
    batches = collect(args.checkpoint, coll, out / "rollout.pt")
    print(json.dumps({"collected_frames": sum(b.numel() for b in batches), "seconds": time.perf_counter() - t0}),
          flush=True)
    rows = []
    for name, ov in variants:
        for seed in args.seeds:
            t1 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                r = study(batches, [*coll, *ov, f"seed={seed}"], args.pairs, Path(tmp))
            r = {"variant": name, "overrides": " ".join(ov), "seed": seed, **r, "seconds": time.perf_counter() - t1}
            rows.append(r)
            print(json.dumps(r), flush=True)
    lines = ["| variant | overrides | seeds | labels | oracle agreement | env reward alone | teacher accuracy | "
             "success share | collision share |", "|---|---|---|---|---|---|---|---|---|"]
    for name, ov in variants:
        rs = [r for r in rows if r["variant"] == name]
        agr = [r["oracle_agreement"] for r in rs]
        mean = sum(agr) / len(agr)
        spread = f" ({min(agr):.3f}-{max(agr):.3f})" if len(agr) > 1 else ""
        acc = sum(r["teacher_accuracy"] for r in rs) / len(rs)
        env = sum(r["env_agreement"] for r in rs) / len(rs)
        lines.append(f"| {name} | `{' '.join(ov)}` | {len(rs)} | {rs[0]['labels']} | {mean:.3f}{spread} | {env:.3f} | {acc:.3f} | "
                     f"{sum(r['success_share'] for r in rs) / len(rs):.3f} | "
                     f"{sum(r['collision_share'] for r in rs) / len(rs):.3f} |")
    (out / "query_study.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"table: {out / 'query_study.md'}")


if __name__ == "__main__":
    main()
