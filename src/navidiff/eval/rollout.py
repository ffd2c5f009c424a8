"""Run a policy on a batched env until every episode has ended, recording what figures need."""
from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import Tensor

from navidiff import keys
from navidiff.envs.crowdnav import CrowdNavEnv


@torch.no_grad()
def rollout_events(env: CrowdNavEnv, policy: TensorDictModule, max_steps: int | None = None) -> dict[str, Tensor]:
    """One episode per env, no auto-reset: each env's first terminal event is kept.

    Returns a dict of tensors: ``robot`` (B, T+1, 2), ``agents`` (B, T+1, N, 2), ``agent_radius``
    (B, N), ``agent_mask`` (B, N), ``agent_is_static`` (B, N), ``goal`` (B, 2), ``robot_radius``
    (B,), ``event`` (B,) (``keys.EVENT_*``), ``steps`` (B,) steps until the event, ``d_min`` (B,)
    minimum robot-agent boundary distance over the episode.
    """
    max_steps = env.cfg.max_steps if max_steps is None else max_steps
    td = env.reset()
    b = env.batch_size[0]
    robot, agents = [td[keys.ROBOT_STATE][:, :2].clone()], [td[keys.AGENTS][..., :2].clone()]
    event = torch.zeros(b, dtype=torch.long, device=env.device)
    steps = torch.full((b,), max_steps, dtype=torch.long, device=env.device)
    d_min = torch.full((b,), float("inf"), device=env.device)
    for t in range(max_steps):
        td = env.step(policy(td))
        nxt = td[keys.NEXT]
        running = event == keys.EVENT_RUNNING
        d_min = torch.where(running, torch.minimum(d_min, nxt[keys.D_MIN].to(d_min.dtype)), d_min)
        ended = running & nxt[keys.DONE].reshape(b)
        event = torch.where(ended, nxt[keys.EVENT], event)
        steps = torch.where(ended, torch.full_like(steps, t + 1), steps)
        # Finished episodes freeze in the record at their last position.
        robot.append(torch.where(running.unsqueeze(-1), nxt[keys.ROBOT_STATE][:, :2], robot[-1]))
        agents.append(torch.where(running.view(b, 1, 1), nxt[keys.AGENTS][..., :2], agents[-1]))
        td = nxt
        if bool((event != keys.EVENT_RUNNING).all()):
            break
    return {
        "robot": torch.stack(robot, 1),
        "agents": torch.stack(agents, 1),
        "agent_radius": td[keys.AGENTS][..., 4],
        "agent_mask": td[keys.AGENT_MASK],
        "agent_is_static": td[keys.AGENT_IS_STATIC],
        "goal": td[keys.ROBOT_STATE][:, 5:7],
        "robot_radius": td[keys.ROBOT_STATE][:, 4],
        "event": event,
        "steps": steps,
        "d_min": d_min,
    }
