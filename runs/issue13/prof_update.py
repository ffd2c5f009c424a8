"""Probe (issue 13): `torch.profiler` of one PPO update (10 minibatch steps of 800 frames) of NaviDIFF's PPO stage at
64 x 25, one thread, after one untimed update; prints the update's seconds and the ops by self time, overall and per
input shape (which products and element-wise passes the diffusion head spends its time on).

    PYTHONPATH=src python runs/issue13/prof_update.py [override ...]     # e.g. algo.epochs=3
"""
import sys
import time
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from navidiff.train.on_policy import update

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "recipes"))
from bench_train import build_stage, stage_overrides  # noqa: E402  (the benchmark's own set-up and stage overrides)

cfg, _, _, _, loss, gae, optim, aux, _, collector = build_stage(
    ["experiment=navidiff", "algo.num_envs=64", "algo.rollout_steps=25", "threads=1",
     *stage_overrides(REPO, "navidiff", "pretrain"), *sys.argv[1:]], 4)
gen = torch.Generator().manual_seed(0)
batches = iter(collector)
update(next(batches), loss, gae, optim, cfg.algo, gen, aux)
t = time.perf_counter()
update(next(batches), loss, gae, optim, cfg.algo, gen, aux)
print("update s", round(time.perf_counter() - t, 3))
with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
    update(next(batches), loss, gae, optim, cfg.algo, gen, aux)
print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25))
print(prof.key_averages(group_by_input_shape=True).table(sort_by="self_cpu_time_total", row_limit=45))
collector.shutdown()
