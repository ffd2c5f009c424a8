"""Probe (issue 13): the NaviDIFF PPO stage's actor log-prob forward + backward on an 800-frame minibatch, fp32 vs
bf16 autocast (CPU, one thread). Prints one JSON line per timed mode (twice each, alternating).

    PYTHONPATH=src python runs/issue13/bf16_probe.py
"""
import json
import time

import torch
from hydra import compose, initialize_config_dir
from navidiff.train.loop import make_models, make_train_env
torch.set_num_threads(1)
with initialize_config_dir(config_dir=str(__import__("pathlib").Path(__file__).resolve().parents[2] / "conf"), version_base="1.3"):
    cfg = compose(config_name="config", overrides=["experiment=navidiff", "algo=ppo", "algo.num_envs=64", "threads=1"])
torch.manual_seed(0)
env = make_train_env(cfg)
actor, critic = make_models(cfg, env)
with torch.no_grad():
    td = env.rollout(13, actor, break_when_any_done=False).reshape(-1)[:800]
def step(autocast):
    actor.zero_grad(set_to_none=True)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
        dist = actor.get_dist(td.clone(False))
        lp = dist.log_prob(td["action"])
    loss = -lp.float().mean()
    loss.backward()
    return loss.item()
for mode in (False, True, False, True):
    step(mode)
    t = time.perf_counter()
    for _ in range(3):
        v = step(mode)
    print(json.dumps({"precision": "bf16" if mode else "fp32", "seconds_per_step": round((time.perf_counter() - t) / 3, 3),
                      "mean_log_prob": v, "frames": int(td.batch_size[0]), "threads": 1,
                      "cpu": torch.backends.cpu.get_cpu_capability()}), flush=True)
