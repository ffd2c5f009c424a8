"""Episodes and fixed-length segments of robot experience for preference queries (B-Pref / PEBBLE).

A *segment* is H consecutive control steps of one episode, a TensorDict with batch (S, H):

- ``ROBOT_STATE`` (S, H, 9), ``AGENTS`` (S, H, N, 5), ``AGENT_MASK`` / ``AGENT_IS_STATIC`` (S, H, N),
  ``PREFERENCE`` (S, H, 3): the observation *before* the step's action (world frame);
- ``ACTION`` (S, H, 2): the world-frame velocity the simulator executed during the step, read from
  the next robot state. It is the holonomic command after the frame rotation and the ``v_pref``
  clip (or a unicycle's ``v (cos, sin)``), so it does not depend on the policy's action frame;
- ``REWARD`` (S, H): the env reward of the step; ``EVENT`` (S, H): the ``keys.EVENT_*`` code after it;
- ``ABSORBING`` (S, H) bool: True on padding steps after the end of an episode.

An episode that ended (``next.done``: success, collision or timeout) and has fewer steps left than H
is padded with absorbing steps: the observation after the last step (the final state, e.g. the
collision pose), its event, action 0, reward 0 (model_design.md section 7: short collision
episodes must not be dropped). An episode cut by the end of the rollout ("open") never gets
absorbing steps: it did not end, so segments only start where H real steps follow.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from navidiff import keys

ABSORBING = "absorbing"  # (S, H) bool, True on the padding steps after an episode's end
STATE_KEYS = (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC, keys.PREFERENCE)
SEGMENT_KEYS = (*STATE_KEYS, keys.ACTION, keys.REWARD, keys.EVENT, ABSORBING)

__all__ = ["ABSORBING", "SEGMENT_KEYS", "STATE_KEYS", "Episodes", "episodes_from_rollout", "sample_segments"]


@dataclass
class Episodes:
    """Episodes of a rollout, padded to the longest one.

    Attributes:
        steps: (E, L) the per-step segment keys (all but ``ABSORBING``); rows past ``length`` are 0.
        final: (E,) ``STATE_KEYS`` and ``EVENT`` after the last step (what absorbing steps copy).
        length: (E,) int64 number of real steps.
        ended: (E,) bool, True when the episode ended (``next.done``), False when the rollout cut it.
        env: (E,) int64 index of the env (rollout row) the episode came from.
    """

    steps: TensorDictBase
    final: TensorDictBase
    length: Tensor
    ended: Tensor
    env: Tensor

    def __len__(self) -> int:
        return int(self.length.shape[0])


def _step_data(td: TensorDictBase) -> TensorDict:
    """Per-step segment keys of a (B, T) rollout."""
    nxt = td.get(keys.NEXT)
    data = {k: td.get(k) for k in STATE_KEYS}
    data[keys.ACTION] = nxt.get(keys.ROBOT_STATE)[..., 2:4]
    data[keys.REWARD] = nxt.get(keys.REWARD).reshape(td.batch_size)
    data[keys.EVENT] = nxt.get(keys.EVENT)
    return TensorDict(data, batch_size=td.batch_size)


def episodes_from_rollout(td: TensorDictBase) -> Episodes:
    """Split a rollout into its episodes.

    Args:
        td: (B, T) or (T,) rollout of a bare `CrowdNavEnv` (``env.rollout(T, policy,
            break_when_any_done=False)``) or a Collector batch: the root holds the observation
            before the action, ``("next", ...)`` the one after it, with auto-resets inside.
            An episode ends at ``("next", "done")``. (A Collector batch may also begin inside an
            episode; its first episode then simply starts late.)

    Returns:
        `Episodes` in row-major order (env, then time).
    """
    if td.batch_dims == 1:
        td = td.unsqueeze(0)
    elif td.batch_dims == 2 and td.names[0] == "time":  # a (T, B) layout: put the envs first
        td = td.transpose(0, 1)
    if td.batch_dims != 2:
        raise ValueError(f"episodes_from_rollout: expected a (B, T) or (T,) rollout, got batch {tuple(td.batch_size)}")
    b, t_len = td.batch_size
    dev = td.device if td.device is not None else torch.device("cpu")
    done = td.get((keys.NEXT, keys.DONE)).reshape(b, t_len).bool()
    starts = torch.zeros_like(done)
    starts[:, 1:] = done[:, :-1]
    local = starts.long().cumsum(1)  # episode index within its env
    per_env = local[:, -1] + 1
    ep = local + (per_env.cumsum(0) - per_env).unsqueeze(1)  # (B, T) global episode index
    time = torch.arange(t_len, device=dev).expand(b, t_len)
    first = torch.where(starts, time, torch.zeros_like(time)).cummax(1).values
    pos = time - first  # step index inside the episode
    n_ep = int(per_env.sum())
    ep_f, pos_f = ep.reshape(-1), pos.reshape(-1)
    length = torch.bincount(ep_f, minlength=n_ep)
    steps_flat = _step_data(td).reshape(-1)
    l_max = int(length.max())
    steps = TensorDict(
        {k: v.new_zeros(n_ep, l_max, *v.shape[1:]) for k, v in steps_flat.items()}, batch_size=[n_ep, l_max]
    )
    steps[ep_f, pos_f] = steps_flat
    # One last step per episode; in row-major order they come in episode order already.
    last = (done | (time == t_len - 1)).reshape(-1)
    final = td.get(keys.NEXT).select(*STATE_KEYS, keys.EVENT).reshape(-1)[last]
    ended = done.reshape(-1)[last]
    env = torch.arange(b, device=dev).unsqueeze(1).expand(b, t_len).reshape(-1)[last]
    return Episodes(steps=steps, final=final, length=length, ended=ended, env=env)


def sample_segments(
    episodes: Episodes, length: int, count: int, generator: torch.Generator, max_tail_pad: int = 0
) -> TensorDict:
    """Draw ``count`` segments of ``length`` = H steps: a uniform episode, then a uniform start.

    Starts are uniform in ``[0, L - H]`` (B-Pref). An ended episode shorter than H starts at 0 and
    is padded with H - L absorbing steps; ``max_tail_pad`` > 0 also lets starts of ended episodes
    run up to that many steps past the end (``H - 1``: any start), which shows terminal events
    more often. Open episodes shorter than H are never drawn.

    Args:
        episodes: from `episodes_from_rollout`.
        length: H.
        count: S.
        generator: the only source of randomness (same generator state, same segments).
        max_tail_pad: at most this many absorbing steps after an ended episode of length >= H.

    Returns:
        (S, H) TensorDict with ``SEGMENT_KEYS``.
    """
    if length < 1 or count < 0:
        raise ValueError(f"sample_segments: length={length} must be >= 1 and count={count} >= 0")
    if not 0 <= max_tail_pad < length:
        raise ValueError(f"sample_segments: max_tail_pad={max_tail_pad}: allowed 0 .. length - 1 = {length - 1}")
    lens = episodes.length
    eligible = torch.nonzero(episodes.ended | (lens >= length)).squeeze(-1)
    if eligible.numel() == 0:
        raise ValueError(
            f"sample_segments: no episode ended or has {length} steps (longest open one: {int(lens.max())} steps)"
        )
    dev = lens.device
    pick = torch.randint(eligible.numel(), (count,), generator=generator, device=dev)
    e = eligible[pick]
    n = lens[e]
    pad = torch.where(episodes.ended[e], max_tail_pad, 0)
    hi = torch.minimum((n - length + pad).clamp_min(0), n - 1)
    u = torch.rand(count, generator=generator, device=dev, dtype=torch.float64)
    start = torch.minimum((u * (hi + 1).double()).long(), hi)
    t = start.unsqueeze(1) + torch.arange(length, device=dev)  # (S, H)
    real = t < n.unsqueeze(1)
    idx = torch.minimum(t, (n - 1).unsqueeze(1))
    seg = episodes.steps[e.unsqueeze(1).expand_as(idx), idx]
    final = episodes.final[e].unsqueeze(1).expand(count, length)
    for key in (*STATE_KEYS, keys.EVENT):
        m = real.reshape(*real.shape, *([1] * (seg.get(key).ndim - 2)))
        seg.set(key, torch.where(m, seg.get(key), final.get(key)))
    seg.set(keys.ACTION, torch.where(real.unsqueeze(-1), seg.get(keys.ACTION), 0.0))
    seg.set(keys.REWARD, torch.where(real, seg.get(keys.REWARD), 0.0))
    seg.set(ABSORBING, ~real)
    return seg
