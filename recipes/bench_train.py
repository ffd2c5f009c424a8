"""Training throughput (collection + PPO update) of an experiment, one JSON line per configuration.

    python recipes/bench_train.py                                   # experiment=navistar, a few sizes
    python recipes/bench_train.py --num-envs 16 64 256 --threads 1 2 --iterations 3
    python recipes/bench_train.py --experiment demo --override env.num_humans=5
    python recipes/bench_train.py --experiment navidiff --stage pretrain        # NaviDIFF's PPO stage
    python recipes/bench_train.py --experiment navistar navistar_ph --num-envs 32 --baseline 2bd9359

Each (experiment, num_envs, threads) runs in its own subprocess (fresh torch thread pool, honest peak
RSS): it builds env, actor, critic, loss and collector exactly as ``run_ppo`` does, runs ``--warmup``
untimed iterations and ``--iterations`` timed ones, and prints frames/s of collection, of the
update and of both together, and the share of each in the iteration's time.

``--baseline REV`` measures the same configurations on git revision REV as well (its tree exported
with ``git archive`` into a temporary folder, its own ``recipes/bench_train.py --worker`` run with
that tree's ``src`` first on ``PYTHONPATH``), alternating current / REV ``--repeats`` times, and
prints one ``"compare"`` line per configuration with the ratios current / REV of the medians: a
speed-up as a ratio measured in one run on one machine, not two absolute figures.
``--current-override`` gives the current tree overrides REV does not know (a new option, measured
against the code before it). ``--baseline-num-envs`` / ``--baseline-rollout-steps`` give REV another batch layout (e.g. each
revision's own experiment default) where the code speed-up and a layout change are compared together. ``--stage
pretrain`` benchmarks a pipeline's PPO stage (``algo=ppo pretrain=null`` on top of the experiment, plus the loss and
optimiser fields of each revision's own ``pretrain`` node, e.g. ``algo.epochs=3``; the batch layout comes from the flags). It never asserts a speed (design.md section 7).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

from navidiff.machine import cpu_model

REPO = Path(__file__).resolve().parents[1]


class Stage(NamedTuple):
    """What `build_stage` builds; aux is the diffusion actor's epsilon loss (or None), fpb the frames per batch."""

    cfg: Any
    env: Any
    actor: Any
    critic: Any
    loss: Any
    gae: Any
    optim: Any
    aux: Any
    fpb: int
    collector: Any


def build_stage(overrides: list[str], batches: int) -> Stage:
    """The PPO run of ``overrides`` as ``run_ppo`` builds it: threads set (`apply_threads`), torch seeded, env,
    models, loss, optimizer, and a collector of ``batches`` batches."""
    import torch

    from navidiff.envs.factory import apply_threads, make_env_config
    from navidiff.models.factory import make_eps_aux_loss
    from navidiff.objectives.ppo import frames_per_batch
    from navidiff.train.loop import make_models, make_train_env
    from navidiff.train.on_policy import make_collector, make_loss, make_optimizer

    cfg = make_env_config(overrides)
    apply_threads(cfg)  # as the training recipes
    torch.manual_seed(int(cfg.seed))
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    fpb = frames_per_batch(cfg.algo)
    return Stage(cfg, env, actor, critic, loss, gae, make_optimizer(cfg.algo, loss), make_eps_aux_loss(actor), fpb,
                 make_collector(env, actor, cfg.algo, batches * fpb))


def worker(args: argparse.Namespace) -> dict:
    """One configuration in this process; returns the JSON record."""
    import torch

    from navidiff.train.on_policy import update

    overrides = [f"experiment={args.experiment}", f"algo.num_envs={args.num_envs}", f"threads={args.threads}"]
    if args.rollout_steps:
        overrides.append(f"algo.rollout_steps={args.rollout_steps}")
    overrides += args.override
    n = args.warmup + args.iterations
    cfg, _, actor, critic, loss, gae, optim, aux, fpb, collector = build_stage(overrides, n + int(args.profile))
    gen = torch.Generator().manual_seed(0)
    t_col = t_upd = 0.0
    batches = iter(collector)
    t = time.perf_counter()
    for i in range(n):
        batch = next(batches)
        t1 = time.perf_counter()
        update(batch, loss, gae, optim, cfg.algo, gen, aux)
        t2 = time.perf_counter()
        if i >= args.warmup:
            t_col, t_upd = t_col + t1 - t, t_upd + t2 - t1
        t = time.perf_counter()
    prof = profile_iteration(batches, loss, gae, optim, cfg.algo, gen, aux, actor, critic) if args.profile else None
    collector.shutdown()
    frames = args.iterations * fpb
    return {**({"profile_seconds": prof} if prof else {}),
        "experiment": args.experiment, "num_envs": int(cfg.algo.num_envs), "rollout_steps": int(cfg.algo.rollout_steps),
        "frames_per_batch": fpb, "iterations": args.iterations, "threads": int(cfg.threads),
        "humans": int(cfg.env.num_humans), "human_policy": str(cfg.env.human_policy),
        "encoder": str(cfg.model.encoder._target_).rsplit(".", 1)[-1], "device": str(cfg.device),
        "collect_frames_per_s": round(frames / t_col, 1), "update_frames_per_s": round(frames / t_upd, 1),
        "train_frames_per_s": round(frames / (t_col + t_upd), 1), "seconds": round(t_col + t_upd, 3),
        "collect_share": round(t_col / (t_col + t_upd), 3), "update_share": round(t_upd / (t_col + t_upd), 3),
        "torch": torch.__version__, "cpu": cpu_model(),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "overrides": list(args.override),
    }


def profile_iteration(batches, loss, gae, optim, algo, gen, aux, actor, critic) -> dict:
    """Seconds of one more iteration by phase: collection, GAE, and over the ``epochs x minibatches`` steps
    the loss forward, backward and optimizer step (the update's own loop, timed); then, on one minibatch,
    the actor's log-prob term and the critic's value term each forward and backward, scaled to the steps."""
    import torch

    from navidiff import keys
    from navidiff.objectives.ppo import normalize_advantage

    out: dict[str, float] = {}
    t = time.perf_counter()
    batch = next(batches)
    out["collect"] = time.perf_counter() - t
    t = time.perf_counter()
    with torch.no_grad():
        gae(batch)
    out["gae"] = time.perf_counter() - t
    flat = batch.reshape(-1)
    normalize_advantage(flat, gae.tensor_keys.advantage)
    n, m = flat.numel(), int(algo.minibatches)
    size, steps = n // m, int(algo.epochs) * m
    params = [p for g in optim.param_groups for p in g["params"]]
    fwd = bwd = opt = 0.0
    for _ in range(int(algo.epochs)):
        perm = torch.randperm(n, generator=gen)
        for i in range(m):
            mb = flat[perm[i * size:(i + 1) * size]]
            t0 = time.perf_counter()
            res = loss(mb)
            total = sum(v for k, v in res.items() if k.startswith("loss_")) + (aux(mb) if aux is not None else 0.0)
            t1 = time.perf_counter()
            optim.zero_grad(set_to_none=True)
            total.backward()
            t2 = time.perf_counter()
            torch.nn.utils.clip_grad_norm_(params, float(algo.max_grad_norm))
            optim.step()
            fwd, bwd, opt = fwd + t1 - t0, bwd + t2 - t1, opt + time.perf_counter() - t2
    out.update({"loss_forward": fwd, "backward": bwd, "optimizer": opt})
    mb = flat[:size]
    for name, run in (("actor", lambda td: actor.get_dist(td).log_prob(td.get(keys.ACTION)).sum()),
                      ("critic", lambda td: critic(td).get(critic.out_keys[-1]).sum())):
        td = mb.select(*[k for k in (*actor.in_keys, *critic.in_keys, keys.ACTION) if k in mb.keys(True)]).clone()
        t0 = time.perf_counter()
        value = run(td)
        t1 = time.perf_counter()
        value.backward()
        t2 = time.perf_counter()
        out[f"{name}_forward"], out[f"{name}_backward"] = (t1 - t0) * steps, (t2 - t1) * steps
    optim.zero_grad(set_to_none=True)
    return {k: round(v, 3) for k, v in out.items()}


STAGE_OVERRIDES = {"pretrain": ["algo=ppo", "pretrain=null"]}  # a pipeline's PPO stage as a plain PPO run
LAYOUT_FIELDS = ("num_envs", "rollout_steps")  # given by --num-envs / --rollout-steps, not by the stage


def stage_overrides(root: Path, experiment: str, stage: str) -> list[str]:
    """The overrides that run ``stage`` of ``experiment`` in tree ``root`` as a plain PPO run: ``algo=ppo
    pretrain=null`` plus ``algo.<field>=<value>`` for each loss / optimiser field of the tree's own ``pretrain``
    node (e.g. experiment=navidiff's ``pretrain.epochs``), so each revision runs its stage as configured."""
    if stage not in STAGE_OVERRIDES:
        return []
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(root / "conf"), version_base=None):
        cfg = compose("config", overrides=[f"experiment={experiment}"])
    node = OmegaConf.to_container(cfg.get(stage) or {}, resolve=True)
    ppo = OmegaConf.load(root / "conf" / "algo" / "ppo.yaml")
    fields = [f"algo.{k}={json.dumps(v)}" for k, v in node.items()
              if k not in LAYOUT_FIELDS and not isinstance(v, (dict, list)) and v != ppo.get(k)]
    for k, v in node.items():  # a mapping field (train_reward_weights): each set entry that differs from algo/ppo's
        if isinstance(v, dict):
            base = ppo.get(k) or {}
            fields += [f"algo.{k}.{sub}={json.dumps(sv)}" for sub, sv in v.items()
                       if sv is not None and sv != base.get(sub)]
    return [*STAGE_OVERRIDES[stage], *fields]
RATIO_FIELDS = ("train_frames_per_s", "collect_frames_per_s", "update_frames_per_s")


def export_revision(rev: str, into: Path) -> Path:
    """The tree of git revision ``rev`` written into ``into`` (``git archive``); returns the folder."""
    archive = subprocess.run(["git", "archive", "--format=tar", rev], cwd=REPO, capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"--baseline {rev}: git archive failed: {archive.stderr.decode().strip()}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive.stdout, check=True)
    return into


def run_worker(root: Path, experiment: str, b: int, t: int, args: argparse.Namespace, overrides: list[str],
               rollout_steps: int | None = None) -> dict:
    """One configuration in a subprocess of the tree ``root`` (its own recipes/bench_train.py and src)."""
    cmd = [sys.executable, str(root / "recipes" / "bench_train.py"), "--worker", "--experiment", experiment,
           "--num-envs", str(b), "--threads", str(t), "--iterations", str(args.iterations), "--warmup", str(args.warmup)]
    if rollout_steps:
        cmd += ["--rollout-steps", str(rollout_steps)]
    if overrides:
        cmd += ["--override", *overrides]
    if args.profile and root == REPO:
        cmd.append("--profile")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root / "src"), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=env)
    if out.returncode != 0:
        return {"experiment": experiment, "num_envs": b, "threads": t, "error": out.stderr.strip()[-2000:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def compare(current: list[dict], base: list[dict], rev: str) -> dict:
    """Ratios current / baseline of the median frames/s, and both revisions' collection and update shares."""
    def med(runs: list[dict], field: str) -> float:
        return statistics.median(r[field] for r in runs)

    out = {"compare": f"current/{rev}", "experiment": current[0]["experiment"], "threads": current[0]["threads"],
           "repeats": len(current),
           "layout_current": f"{current[0]['num_envs']}x{current[0]['rollout_steps']}",
           "layout_baseline": f"{base[0]['num_envs']}x{base[0]['rollout_steps']}"}
    for field in RATIO_FIELDS:
        out[field.replace("frames_per_s", "ratio")] = round(med(current, field) / med(base, field), 3)
        out[f"{field}_current"], out[f"{field}_baseline"] = med(current, field), med(base, field)
    for name, runs in (("current", current), ("baseline", base)):  # from the frames/s, which every revision prints
        t_col, t_upd = 1.0 / med(runs, "collect_frames_per_s"), 1.0 / med(runs, "update_frames_per_s")
        out[f"collect_share_{name}"] = round(t_col / (t_col + t_upd), 3)
    out["cpu"] = current[0]["cpu"]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", nargs="+", default=["navistar"], help="conf/experiment/<name>.yaml (one or more)")
    p.add_argument("--stage", choices=["all", *STAGE_OVERRIDES], default="all",
                   help="pretrain: the PPO stage of a pipeline experiment (navidiff)")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64, 256], help="env batch sizes (algo.num_envs)")
    p.add_argument("--threads", type=int, nargs="+", default=[1], help="torch intra-op thread counts")
    p.add_argument("--rollout-steps", type=int, default=None, help="algo.rollout_steps (default: the experiment's)")
    p.add_argument("--iterations", type=int, default=2, help="timed iterations")
    p.add_argument("--warmup", type=int, default=1, help="untimed iterations first")
    p.add_argument("--override", nargs="*", default=[], help="extra Hydra overrides, e.g. env.num_humans=5")
    p.add_argument("--current-override", nargs="*", default=[],
                   help="with --baseline: overrides for the current tree only (a new option REV does not know)")
    p.add_argument("--baseline", default=None, metavar="REV", help="also run git revision REV; print the ratios")
    p.add_argument("--repeats", type=int, default=3, help="with --baseline: alternating runs per revision")
    p.add_argument("--baseline-num-envs", type=int, default=None,
                   help="with --baseline: the baseline's num_envs (default: the same as the current run's)")
    p.add_argument("--baseline-rollout-steps", type=int, default=None,
                   help="with --baseline: the baseline's rollout_steps (default: --rollout-steps)")
    p.add_argument("--profile", action="store_true",
                   help="also time one more iteration by phase (profile_seconds; current tree only)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        args.experiment, args.num_envs, args.threads = args.experiment[0], args.num_envs[0], args.threads[0]
        print(json.dumps(worker(args)), flush=True)
        return
    with tempfile.TemporaryDirectory(prefix="navidiff-bench-") as tmp:
        base_root = export_revision(args.baseline, Path(tmp)) if args.baseline else None
        for experiment in args.experiment:
            stage = {REPO: stage_overrides(REPO, experiment, args.stage)}
            if base_root is not None:
                stage[base_root] = stage_overrides(base_root, experiment, args.stage)
            for b in args.num_envs:
                for t in args.threads:
                    if base_root is None:
                        own = [*stage[REPO], *args.override, *args.current_override]
                        print(json.dumps(run_worker(REPO, experiment, b, t, args, own, args.rollout_steps)),
                              flush=True)
                        continue
                    runs: dict[str, list[dict]] = {"current": [], "baseline": []}
                    layout = {"current": (b, args.rollout_steps),
                              "baseline": (args.baseline_num_envs or b, args.baseline_rollout_steps or args.rollout_steps)}
                    for _ in range(max(1, args.repeats)):
                        for name, root in (("current", REPO), ("baseline", base_root)):
                            own = [*stage[root], *args.override] + (args.current_override if name == "current" else [])
                            rec = {"revision": "current" if name == "current" else args.baseline,
                                   **run_worker(root, experiment, layout[name][0], t, args, own, layout[name][1])}
                            print(json.dumps(rec), flush=True)
                            if "error" not in rec:
                                runs[name].append(rec)
                    if runs["current"] and runs["baseline"]:
                        print(json.dumps(compare(runs["current"], runs["baseline"], args.baseline)), flush=True)


if __name__ == "__main__":
    main()
