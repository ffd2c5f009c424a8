"""`PreferenceSelect`: the deployed command chosen by the preference among the actor's proposals (``select``).

The trained actor's deterministic action (the diffusion actor's medoid candidate, the Gaussian actor's median)
is one of several commands the same network proposes: the diffusion actor's K candidates, and the action
turned by each of ``rotations`` (rad) at each of ``scales`` of its speed. Each proposal u is scored by what
it would do over the next ``horizon`` seconds if every human kept its observed velocity and the robot kept u
(the robot-centric frame of the newest observation, human n at relative position r_n with velocity v_n,
relative motion d_n(t) = r_n + (v_n - u) t):

- **side** (only where the preference asks for a side sigma = +-1): the humans it would pass on the other side.
  A pass is the metric's (`navidiff.eval.compliance.step_passes`): the human goes from ahead to abeam along the
  heading h = u / |u| (at t* = h.r_n / h.(u - v_n) in (0, horizon]) within ``side_radius`` centre distance
  (default 2 m: the metric's 1.5 m plus a margin for the prediction's error), on the side sign(h x d_n(t*))
  (+1: the human on the robot's left, the robot passing on the right);
- **gap**: the preferred social distance d* minus the smallest predicted surface gap min_t |d_n(t)| - (r + r_n)
  over t in [0, horizon] and the humans, where positive (m);
- **collision**: 1 when that smallest gap is below 0;

``cost = w_side * side + w_gap * gap + w_collision * collision + w_deviation * |u - action|`` and the command
is the proposal of least cost (the actor's own action first, so it is kept on a tie: with nothing to honour,
the selection changes nothing). Proposals are clipped to the speed the robot will drive (v_pref, or
speed_fraction * v_pref under the speed cap) before they are scored. Static obstacles are not humans here.

Only the deterministic action is selected: training collects from the actor's distribution, untouched; the
selection runs wherever the deployed policy does (validation, evaluation, ``navigate.py``, the Planner and
the exported policy). Holonomic robot-frame actions only (a unicycle's (v, omega) is not a velocity).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import torch
from torch import Tensor, nn

from navidiff.models.stages import from_pre_tanh
from navidiff.sim.kinematics import holonomic

__all__ = ["SELECT_MODES", "PreferenceSelect", "SelectSettings", "check_select"]

SELECT_MODES = ("none", "preference")  # select.mode


@dataclass(frozen=True)
class SelectSettings:
    """The ``select`` node (conf/config.yaml documents each field)."""

    mode: str = "none"
    horizon: float = 3.0
    rotations: tuple[float, ...] = (-1.2, -0.9, -0.6, -0.3, 0.3, 0.6, 0.9, 1.2)
    scales: tuple[float, ...] = (1.0,)
    side_radius: float = 2.0
    w_side: float = 1.0
    w_gap: float = 2.0
    w_collision: float = 10.0
    w_deviation: float = 0.01

    @property
    def on(self) -> bool:
        return self.mode == "preference"


def check_select(node: Mapping[str, Any] | None, where: str = "select") -> SelectSettings:
    """The ``select`` node as `SelectSettings` (absent, as in configs before it: mode none); a bad field raises
    naming it, its value and what is allowed."""
    if node is None:
        return SelectSettings()
    node = dict(node)
    allowed = set(SelectSettings.__dataclass_fields__)
    unknown = sorted(set(node) - allowed)
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown field (allowed: {', '.join(sorted(allowed))})")
    mode = node.get("mode", "none")
    if mode not in SELECT_MODES:
        raise ValueError(f"{where}.mode={mode!r}: allowed: {', '.join(SELECT_MODES)} (none: the actor's own "
                         "deterministic action; preference: the proposal that best honours the preference)")
    out: dict[str, Any] = {"mode": mode}
    for name in ("horizon", "side_radius"):
        if name in node:
            value = node[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{where}.{name}={value!r}: must be a finite number > 0")
            out[name] = float(value)
    for name in ("w_side", "w_gap", "w_collision", "w_deviation"):
        if name in node:
            value = node[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{where}.{name}={value!r}: must be a finite number >= 0")
            out[name] = float(value)
    for name, low in (("rotations", None), ("scales", 0.0)):
        if name in node:
            values = node[name]
            if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
                raise ValueError(f"{where}.{name}={values!r}: must be a list of numbers")
            values = list(values)
            bad = [v for v in values if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                   or (low is not None and v <= low) or (name == "rotations" and abs(v) > math.pi)]
            if bad:
                allowed_text = "in [-pi, pi] rad" if name == "rotations" else "> 0 (fractions of the action's speed)"
                raise ValueError(f"{where}.{name}={values!r}: {bad[0]!r} is not a number {allowed_text}")
            out[name] = tuple(float(v) for v in values)
    return SelectSettings(**out)


class PreferenceSelect(nn.Module):
    """``action`` (B, 2), [``cand_actions`` (B, K, 2) pre-tanh,] ``agents_rc`` (B, N, 7), ``agent_mask``,
    ``agent_is_static`` (B, N), ``robot_rc`` (B, 9), ``preference`` (B, 3) -> ``action`` (B, 2), robot frame.

    The module docstring defines the proposals and their cost. ``low`` / ``high``: the actor's action box (to
    squash the candidates as its distribution does); ``mixture``: the actor has candidates (its forward then
    takes ``cand_actions``); ``speed_cap``: proposals are scored at the capped speed.
    """

    def __init__(self, settings: SelectSettings, low: Tensor, high: Tensor, mixture: bool,
                 speed_cap: bool = False) -> None:
        super().__init__()
        self.settings, self.mixture, self.speed_cap = settings, bool(mixture), bool(speed_cap)
        self.register_buffer("low", torch.as_tensor(low).detach().clone())
        self.register_buffer("high", torch.as_tensor(high).detach().clone())
        angles = torch.tensor((0.0,) + tuple(settings.rotations), dtype=torch.float64)
        scales = torch.tensor(settings.scales, dtype=torch.float64)
        self.register_buffer("angles", angles.repeat(len(scales)))
        self.register_buffer("scales", scales.repeat_interleave(len(angles)))

    def forward(self, action: Tensor, *rest: Tensor) -> Tensor:
        if self.mixture:
            cand, agents_rc, mask, is_static, robot_rc, preference = rest
            box = from_pre_tanh(cand, self.low, self.high)
        else:
            agents_rc, mask, is_static, robot_rc, preference = rest
            box = None
        return self.choose(action, box, agents_rc, mask, is_static, robot_rc, preference)

    def proposals(self, action: Tensor, candidates: Tensor | None) -> Tensor:
        """(B, P, 2): the action itself, the candidates (in the box), then the action turned and scaled."""
        c, s = torch.cos(self.angles).to(action.dtype), torch.sin(self.angles).to(action.dtype)
        k = self.scales.to(action.dtype)
        x, y = action[:, None, 0], action[:, None, 1]
        turned = k.unsqueeze(-1) * torch.stack([x * c - y * s, x * s + y * c], dim=-1)  # (B, R, 2), row 0 = action
        parts = [action.unsqueeze(1)] + ([candidates] if candidates is not None else []) + [turned[:, 1:]]
        return torch.cat(parts, dim=1)

    def costs(self, u: Tensor, agents_rc: Tensor, humans: Tensor, preference: Tensor) -> dict[str, Tensor]:
        """Per proposal (B, P): ``side`` (predicted wrong-side passes), ``gap`` (m short of d*), ``collision``."""
        st = self.settings
        r, v, rsum = agents_rc[..., 0:2].unsqueeze(1), agents_rc[..., 2:4].unsqueeze(1), agents_rc[..., 6].unsqueeze(1)
        rel_v = v - u.unsqueeze(2)  # (B, P, N, 2): the human's velocity relative to the robot
        speed = torch.linalg.vector_norm(u, dim=-1).clamp_min(1e-9)
        h = (u / speed.unsqueeze(-1)).unsqueeze(2)  # (B, P, 1, 2)
        ahead = (r * h).sum(-1)
        closing = -(rel_v * h).sum(-1)
        t_pass = ahead / closing.clamp_min(1e-9)
        at_pass = r + rel_v * t_pass.unsqueeze(-1)
        lateral = h[..., 0] * at_pass[..., 1] - h[..., 1] * at_pass[..., 0]
        sigma = preference[:, 1].reshape(-1, 1, 1)
        passes = humans.unsqueeze(1) & (ahead > 0) & (closing > 0) & (t_pass <= st.horizon) & \
            (lateral.abs() < st.side_radius)
        wrong = passes & (torch.sign(lateral) != sigma) & (sigma != 0)
        t_min = (-(r * rel_v).sum(-1) / (rel_v * rel_v).sum(-1).clamp_min(1e-12)).clamp(0.0, st.horizon)
        gap = torch.linalg.vector_norm(r + rel_v * t_min.unsqueeze(-1), dim=-1) - rsum
        gap = torch.where(humans.unsqueeze(1), gap, torch.full_like(gap, math.inf)).amin(-1)  # (B, P)
        short = (preference[:, 0:1] - gap).clamp_min(0.0)
        return {"side": wrong.sum(-1).to(u.dtype), "gap": torch.where(torch.isfinite(short), short, torch.zeros_like(short)),
                "collision": (gap < 0).to(u.dtype)}

    def choose(self, action: Tensor, candidates: Tensor | None, agents_rc: Tensor, mask: Tensor, is_static: Tensor,
               robot_rc: Tensor, preference: Tensor) -> Tensor:
        """The selected command (B, 2); ``candidates`` (B, K, 2) already in the action box, or None."""
        st = self.settings
        u = self.proposals(action, candidates)
        v_max = robot_rc[:, 1] * (preference[:, 2] if self.speed_cap else 1.0)
        u = holonomic(u, v_max.unsqueeze(-1), torch.zeros_like(u[..., 0]))[0]  # the simulator's norm clip
        humans = mask.bool() & ~is_static.bool()
        c = self.costs(u, agents_rc, humans, preference)
        cost = st.w_side * c["side"] + st.w_gap * c["gap"] + st.w_collision * c["collision"] + \
            st.w_deviation * torch.linalg.vector_norm(u - u[:, :1], dim=-1)
        best = cost.argmin(dim=1)  # first minimum: the action itself on a tie
        chosen = u.gather(1, best[:, None, None].expand(-1, 1, 2)).squeeze(1)
        return torch.where((best == 0).unsqueeze(-1), action, chosen)  # kept: exactly the actor's action
