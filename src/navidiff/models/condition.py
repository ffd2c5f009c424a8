"""The condition I_C of the NaviDIFF heads: human preferences plus pooled static-obstacle features.

I_C is a fixed-size vector per env, whatever the number of agents:

    cond = [preference (3), mean_k phi(o_k), max_k phi(o_k)]          (B, 3 + 2 * width)

where ``preference = [social_distance, passing_side, speed_fraction]`` is the env's per-episode
``keys.PREFERENCE`` (a later stage fills it from language), ``o_k`` are the robot-centric rows
``agents_rc`` (7 features) of the *static* obstacles of the current frame and ``phi`` is a small
learned MLP. Both pools run over real static obstacles only; with none they are 0. The vector is
therefore invariant to permutations of the agents and to the values of padded slots.

With ``normalize`` (``model.actor.pref_norm``) the preference enters as ``(preference - PREFERENCE_CENTRE) /
PREFERENCE_SPREAD``: the social distance 0.2-0.6 m and the speed fraction 0.6-1.0 of Table P's grid each span
[-1, 1], as the side does, instead of a 0.4-wide slice of one input among 3 + 2 * width. The PH layer and the
rewards read the preference itself, never this.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from navidiff.models.heads import make_mlp

__all__ = ["PREFERENCE_CENTRE", "PREFERENCE_SPREAD", "ConditionEncoder", "last_frame"]

PREFERENCE_DIM = 3
PREFERENCE_CENTRE = (0.4, 0.0, 0.8)  # [m, side, fraction]: the middle of Table P's grid (docs/metrics.md)
PREFERENCE_SPREAD = (0.2, 1.0, 0.2)  # half its range: 0.2-0.6 m, -1..1, 0.6-1.0 -> [-1, 1]


def last_frame(x: Tensor, history: int, trailing: int) -> Tensor:
    """The newest frame of a history window ``(*b, T, ...)`` (``history > 0``), else ``x`` itself.

    ``trailing`` is the number of per-frame dims (1 for robot (T, 9), 2 for agents (T, N, 7)).
    """
    return x.select(x.dim() - trailing - 1, -1) if history > 0 else x


class ConditionEncoder(nn.Module):
    """``preference`` (*b, 3), ``agents_rc`` (*b, [T,] N, F), ``agent_mask``, ``agent_is_static`` (*b, [T,] N)
    -> ``cond`` (*b, 3 + 2 * width) (the module docstring's I_C).

    Args:
        agent_dim: F, features per agent row (7 for ``keys.AGENTS_RC``).
        history: T of the window the inputs come in (0: flat keys); only the newest frame is read.
        width: output width of the per-obstacle MLP ``phi``; hidden: its hidden width.
        normalize: the preference columns of ``cond`` centred and scaled (module docstring).
    """

    normalize = False  # class default: an encoder pickled before the option (a saved policy.pt) reads as raw

    def __init__(self, agent_dim: int, history: int, width: int = 16, hidden: int = 32,
                 normalize: bool = False) -> None:
        super().__init__()
        if not isinstance(normalize, bool):
            raise ValueError(f"actor.pref_norm={normalize!r}: must be true or false")
        self.normalize = normalize
        # not persistent: a checkpoint's state_dict is the same with or without (the config says which)
        self.register_buffer("centre", torch.tensor(PREFERENCE_CENTRE), persistent=False)
        self.register_buffer("spread", torch.tensor(PREFERENCE_SPREAD), persistent=False)
        for name, v in (("width", width), ("hidden", hidden)):
            if int(v) != v or v < 1:
                raise ValueError(f"condition.{name}={v!r}: must be an integer >= 1")
        self.history, self.width = int(history), int(width)
        self.out_dim = PREFERENCE_DIM + 2 * self.width
        self.phi = make_mlp(agent_dim, [hidden], width, "silu", out_gain=1.0)

    def forward(self, preference: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> Tensor:
        agents = last_frame(agents, self.history, 2)
        static = (last_frame(mask, self.history, 1) & last_frame(is_static, self.history, 1)).unsqueeze(-1)
        feat = self.phi(torch.where(static, agents, torch.zeros_like(agents)))  # (*b, N, width)
        count = static.sum(-2).clamp_min(1).to(feat.dtype)
        mean = torch.where(static, feat, torch.zeros_like(feat)).sum(-2) / count
        low = torch.finfo(feat.dtype).min
        top = torch.where(static, feat, torch.full_like(feat, low)).amax(-2)
        top = torch.where(static.any(-2), top, torch.zeros_like(top))
        pref = preference.to(feat.dtype)
        if self.normalize:
            pref = (pref - self.centre.to(feat.dtype)) / self.spread.to(feat.dtype)
        return torch.cat([pref, mean, top], dim=-1)
