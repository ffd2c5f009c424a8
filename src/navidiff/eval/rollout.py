"""Run a policy on a batched env until every episode has ended, recording what metrics and figures need."""
from __future__ import annotations

from typing import Callable

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor

from navidiff import keys
from navidiff.envs.crowdnav import CrowdNavEnv


@torch.no_grad()
def rollout_events(
    env: CrowdNavEnv,
    policy: TensorDictModule,
    max_steps: int | None = None,
    on_step: Callable[[int], None] | None = None,
) -> dict[str, Tensor | float]:
    """One episode per env, no auto-reset: each env's first terminal event is kept.

    The loop stops as soon as every episode has ended (or after ``max_steps``), so ``T`` below is
    the number of steps actually run. Step ``t`` is the transition from state ``t`` to ``t + 1``.
    After an episode's event its entries are padding: positions and the agent mask freeze at the
    last state, ``robot_vel`` and ``reward`` are 0 and ``d_min_t`` is NaN; ``alive`` tells them apart.

    Args:
        env: a bare :class:`CrowdNavEnv` (world-frame ``robot_state`` / ``agents`` keys).
        policy: module reading the env's observation and writing ``action``.
        max_steps: step cap; defaults to ``env.cfg.max_steps`` (the time limit). Episodes still
            running at the cap keep ``event`` 0 (``keys.EVENT_RUNNING``) and ``steps = T``.
        on_step: called after every step with the number of episodes ended so far (a progress
            bar); it costs no extra host sync, the early-stop check needs that count anyway.

    Returns:
        A dict with ``robot`` (B, T+1, 2) positions, ``agents`` (B, T+1, N, 2), ``agent_radius``
        (B, N), ``agent_mask`` (B, N) and ``agent_is_static`` (B, N) of the last state,
        ``agent_mask_t`` (B, T+1, N) the mask of every state, ``goal`` (B, 2), ``start`` (B, 2),
        ``robot_radius`` (B,), ``v_pref`` (B,), ``event`` (B,) (``keys.EVENT_*``), ``steps`` (B,)
        steps until the event, ``d_min`` (B,) minimum swept robot-agent boundary distance over the
        episode, and per step ``robot_vel`` (B, T, 2) the velocity applied (so
        ``robot[:, t+1] = robot[:, t] + robot_vel[:, t] * dt``), ``d_min_t`` (B, T) the swept
        distance of the step, ``reward`` (B, T), ``alive`` (B, T) bool (``t < steps``: the step
        belongs to the episode, the terminal one included); ``preference`` (B, 3) the episode's
        [social_distance, passing_side, speed_fraction]; ``dt`` is ``env.cfg.time_step`` (float).
    """
    max_steps = env.cfg.max_steps if max_steps is None else max_steps
    td = env.reset()
    b = env.batch_size[0]
    robot, agents = [td[keys.ROBOT_STATE][:, :2].clone()], [td[keys.AGENTS][..., :2].clone()]
    mask_t = [td[keys.AGENT_MASK].clone()]
    start, v_pref = td[keys.ROBOT_STATE][:, :2].clone(), td[keys.ROBOT_STATE][:, 7].clone()
    preference = td[keys.PREFERENCE].clone()  # drawn at reset, constant over the episode
    vel, d_min_t, reward, alive = [], [], [], []
    event = torch.zeros(b, dtype=torch.long, device=env.device)
    steps = torch.full((b,), max_steps, dtype=torch.long, device=env.device)
    d_min = torch.full((b,), float("inf"), device=env.device)
    for t in range(max_steps):
        td = env.step(policy(td))
        nxt = td[keys.NEXT]
        running = event == keys.EVENT_RUNNING
        d_step = nxt[keys.D_MIN].to(d_min.dtype)
        d_min = torch.where(running, torch.minimum(d_min, d_step), d_min)
        ended = running & nxt[keys.DONE].reshape(b)
        event = torch.where(ended, nxt[keys.EVENT], event)
        steps = torch.where(ended, torch.full_like(steps, t + 1), steps)
        alive.append(running)
        run2 = running.unsqueeze(-1)
        vel.append(torch.where(run2, nxt[keys.ROBOT_STATE][:, 2:4], 0.0))
        d_min_t.append(torch.where(running, d_step, float("nan")))
        reward.append(torch.where(running, nxt[keys.REWARD].reshape(b), 0.0))
        # Finished episodes freeze in the record at their last position.
        robot.append(torch.where(run2, nxt[keys.ROBOT_STATE][:, :2], robot[-1]))
        agents.append(torch.where(running.view(b, 1, 1), nxt[keys.AGENTS][..., :2], agents[-1]))
        mask_t.append(torch.where(run2, nxt[keys.AGENT_MASK], mask_t[-1]))
        td = nxt
        n_ended = int((event != keys.EVENT_RUNNING).sum())
        if on_step is not None:
            on_step(n_ended)
        if n_ended == b:
            break
    return {
        "robot": torch.stack(robot, 1),
        "agents": torch.stack(agents, 1),
        "agent_radius": td[keys.AGENTS][..., 4],
        "agent_mask": td[keys.AGENT_MASK],
        "agent_mask_t": torch.stack(mask_t, 1),
        "agent_is_static": td[keys.AGENT_IS_STATIC],
        "goal": td[keys.ROBOT_STATE][:, 5:7],
        "start": start,
        "robot_radius": td[keys.ROBOT_STATE][:, 4],
        "v_pref": v_pref,
        "event": event,
        "steps": steps,
        "d_min": d_min,
        "robot_vel": torch.stack(vel, 1),
        "d_min_t": torch.stack(d_min_t, 1),
        "reward": torch.stack(reward, 1),
        "alive": torch.stack(alive, 1),
        "preference": preference,
        "dt": float(env.cfg.time_step),
    }


_STATE_KEYS = ("robot", "agents", "agent_mask_t")  # (B, T+1, ...): padded by repeating the last state
_STEP_PAD = {"robot_vel": 0.0, "d_min_t": float("nan"), "reward": 0.0, "alive": False}  # (B, T, ...) padding


def concat_records(records: list[dict[str, Tensor | float]]) -> dict[str, Tensor | float]:
    """`rollout_events` records of consecutive episode chunks -> one record of all their episodes.

    Chunks that ran fewer steps are padded to the longest as `rollout_events` pads an ended episode
    (states repeat the last one, ``robot_vel`` / ``reward`` 0, ``d_min_t`` NaN, ``alive`` False), so the
    result equals the record of one batch holding every episode.
    """
    if len(records) == 1:
        return records[0]
    steps = max(int(r["robot_vel"].shape[1]) for r in records)
    out: dict[str, Tensor | float] = {"dt": records[0]["dt"]}
    for name, first in records[0].items():
        if name == "dt":
            continue
        parts = []
        for r in records:
            x = r[name]
            if name in _STATE_KEYS:
                x = torch.cat([x, x[:, -1:].expand(-1, steps + 1 - x.shape[1], *x.shape[2:])], dim=1)
            elif name in _STEP_PAD:
                pad = x.new_full((x.shape[0], steps - x.shape[1], *x.shape[2:]), _STEP_PAD[name])
                x = torch.cat([x, pad], dim=1)
            parts.append(x)
        out[name] = torch.cat(parts, dim=0)
    return out
