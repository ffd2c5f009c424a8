"""ORCA demonstrations for the imitation phase of ``algo=value`` (CrowdNav's ``il_policy = orca``).

The simulator itself runs ``algo.il_episodes`` episodes with the robot driven by navidiff's ORCA robot
policy (`navidiff.policies.orca`, margin ``algo.il_safety_space``, CrowdNav's robot ORCA otherwise:
neighbour distance 10 m, 10 neighbours, time horizon 5 s). Each step records the observation the
value network reads (`navidiff.objectives.value.OBS_KEYS`: the flat robot-centric frame of the
state before the action) and the reward; each episode that ends in a success or a collision (CrowdNav
stores no timeout) gives its (observation, Monte-Carlo return) pairs.

The set is cached as ``<run_dir>/demonstrations.pt`` (atomic write) and reused when present, provided it
was made with the same settings (`demonstration_config`); otherwise the load fails naming the fields.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict

from navidiff import keys
from navidiff.envs.factory import make_env
from navidiff.envs.transforms import robot_centric
from navidiff.files import read_file
from navidiff.objectives.value import mc_returns
from navidiff.policies.factory import make_orca_policy
from navidiff.train.checkpoint import atomic_save

__all__ = ["DEMO_FILE", "DEMO_SLOT_BASE", "demonstration_config", "load_or_make_demonstrations",
           "make_demonstrations"]

DEMO_FILE = "demonstrations.pt"
DEMO_SLOT_BASE = 1_000_000  # demo episode i is slot DEMO_SLOT_BASE + i of the training seed: never a training env's
ORCA_ROBOT = {"radius_inflation": 0.01, "neighbor_dist": 10.0, "max_neighbors": 10, "time_horizon": 5.0}  # CrowdNav


def demonstration_config(cfg: DictConfig) -> dict[str, Any]:
    """What the demonstration set depends on: the env (robot holonomic, as CrowdNav's ORCA robot), the
    observed heading, seed, episodes, ORCA margin, discount, dtype."""
    env = OmegaConf.to_container(cfg.env, resolve=True)
    use_heading = env["robot"]["kinematics"] == "unicycle"
    env["robot"]["kinematics"] = "holonomic"  # CrowdNav's IL robot takes its ORCA policy's holonomic kinematics
    algo = cfg.algo
    return {"env": env, "use_heading": use_heading, "seed": int(cfg.seed), "episodes": int(algo.il_episodes),
            "safety_space": float(algo.il_safety_space), "gamma": float(algo.gamma), "dtype": str(cfg.dtype),
            "orca": dict(ORCA_ROBOT)}


@torch.no_grad()
def _rollout(demo: dict[str, Any], first: int, count: int, device: str) -> tuple[TensorDict, torch.Tensor]:
    """Episodes ``first .. first + count - 1`` of the set -> their kept pairs, and their events (count,)."""
    env = make_env(demo["env"], batch_size=count, device=device, dtype=demo["dtype"], seed=demo["seed"],
                   transforms=False, first_slot=DEMO_SLOT_BASE + first)
    policy = make_orca_policy(demo["env"], safety_space=demo["safety_space"], **demo["orca"])
    td = env.reset()
    steps: dict[str, list[torch.Tensor]] = {k: [] for k in (*_OBS, "reward", "alive")}
    event = torch.zeros(count, dtype=torch.long, device=env.device)
    for _ in range(env.cfg.max_steps):
        running = event == keys.EVENT_RUNNING
        robot_rc, agents_rc = robot_centric(td[keys.ROBOT_STATE], td[keys.AGENTS], td[keys.AGENT_MASK],
                                            demo["use_heading"])
        for k, v in zip(_OBS, (robot_rc, agents_rc, td[keys.AGENT_MASK], td[keys.AGENT_IS_STATIC])):
            steps[k].append(v.clone())
        nxt = env.step(policy(td))[keys.NEXT]
        steps["reward"].append(nxt[keys.REWARD].reshape(count))
        steps["alive"].append(running)
        event = torch.where(running & nxt[keys.DONE].reshape(count), nxt[keys.EVENT], event)
        td = nxt
        if bool((event != keys.EVENT_RUNNING).all()):
            break
    seq = {k: torch.stack(v, 1) for k, v in steps.items()}  # (count, T, ...)
    discount = demo["gamma"] ** (env.cfg.time_step * td[keys.ROBOT_STATE][:, 7])
    value = mc_returns(seq["reward"], seq["alive"], discount)
    keep = seq["alive"] & ((event == keys.EVENT_SUCCESS) | (event == keys.EVENT_COLLISION)).unsqueeze(1)
    rows = {k: seq[k][keep] for k in _OBS}
    rows[keys.VALUE_TARGET] = value[keep].unsqueeze(-1)
    return TensorDict(rows, batch_size=[int(keep.sum())]), event


_OBS = (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC)


def make_demonstrations(cfg: DictConfig, batch: int) -> tuple[TensorDict, dict[str, Any]]:
    """The demonstration pairs (n,) in episode order, and stats (episodes, success / collision / timeout rates)."""
    demo = demonstration_config(cfg)
    parts, events = [], []
    for first in range(0, demo["episodes"], batch):
        rows, event = _rollout(copy.deepcopy(demo), first, min(batch, demo["episodes"] - first), str(cfg.device))
        parts.append(rows)
        events.append(event)
    if not parts:
        return TensorDict({}, batch_size=[0]), {"episodes": 0, "pairs": 0}
    event = torch.cat(events)
    stats = {"episodes": int(event.numel()), "pairs": int(sum(p.shape[0] for p in parts))}
    for code in (keys.EVENT_SUCCESS, keys.EVENT_COLLISION, keys.EVENT_TIMEOUT):
        stats[f"{keys.EVENT_NAMES[code]}_rate"] = float((event == code).float().mean())
    return torch.cat(parts), stats


def load_or_make_demonstrations(cfg: DictConfig, run_dir: Path, batch: int) -> tuple[TensorDict, dict[str, Any]]:
    """``<run_dir>/demonstrations.pt`` when present (its settings must match), else made and saved atomically."""
    path = Path(run_dir) / DEMO_FILE
    wanted = demonstration_config(cfg)
    if path.exists():
        stored = read_file(path, "demonstration set")
        diff = sorted(k for k in set(wanted) | set(stored.get("config", {}))
                      if wanted.get(k) != stored.get("config", {}).get(k))
        if diff:
            raise ValueError(f"{str(path)!r} holds demonstrations made with other settings ({', '.join(diff)} "
                             "differ); delete it to make a new set, or pick another run_dir")
        return stored["data"], stored["stats"]
    data, stats = make_demonstrations(cfg, batch)
    atomic_save({"config": wanted, "data": data, "stats": stats}, path)
    return data, stats
