"""TensorDict-facing adapters of the NaviDIFF stages: observation keys in, stage keys out.

* `PortHamiltonianStage`: robot-centric observation (newest frame) + ``agent_feat`` + ``preference``
  -> ``ph_action``, ``ph_force``, ``ph_energy`` (+ debug matrices) via `PortHamiltonianLayer`.
* `AnchoredGaussianHead`: the Gaussian head whose pre-tanh location starts at the PH action
  (NaviSTAR+PH).
* `LeapfrogStage`: `LeapfrogHead` with the PH action (if any) mapped to the pre-tanh anchor, and
  the auxiliary epsilon-MSE on the collected actions (`LeapfrogStage.aux_loss`).
* `ScaleHead`: ``robot_feat`` -> the mixture's per-dimension pre-tanh std.
* `to_pre_tanh`: an action in the box -> the pre-tanh space of the squashed policies.

Frames: the PH layer works in the robot-centric frame of `navidiff.envs.transforms` (robot at the
origin, goal at ``(dg, 0)``), which is also the frame of the actor's commands (``action_frame:
robot``), so ``ph_action`` is directly a command.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from navidiff.models.condition import last_frame
from navidiff.models.diffusion import LeapfrogHead
from navidiff.models.heads import GaussianHead, ScaleMap, make_mlp
from navidiff.models.port_hamiltonian import PortHamiltonianLayer

__all__ = ["ANCHOR_SHRINK", "AnchoredGaussianHead", "LeapfrogStage", "PortHamiltonianStage", "ScaleHead",
           "from_pre_tanh", "to_pre_tanh"]

ANCHOR_SHRINK = 0.99  # |normalised anchor| <= 0.99 before atanh: pre-tanh anchors stay within atanh(0.99) = 2.65


def to_pre_tanh(action: Tensor, low: Tensor, high: Tensor, shrink: float = ANCHOR_SHRINK) -> Tensor:
    """``z = atanh(shrink * (2 (a - low) / (high - low) - 1))`` for actions a in the box (smooth for |.| <= 1)."""
    unit = (2.0 * (action - low) / (high - low) - 1.0).clamp(-1.0, 1.0)
    return torch.atanh(shrink * unit)


def from_pre_tanh(z: Tensor, low: Tensor, high: Tensor) -> Tensor:
    """``a = low + (high - low) (tanh(z) + 1) / 2``: pre-tanh locations in the action box (the squashed median)."""
    return low + (high - low) * (torch.tanh(z) + 1.0) / 2.0


class PortHamiltonianStage(nn.Module):
    """``robot_rc`` (B, [T,] 9), ``agents_rc`` (B, [T,] N, 7), ``agent_mask``, ``agent_is_static`` (B, [T,] N),
    ``agent_feat`` (B, N+1, d), ``preference`` (B, 3) -> ``ph_action`` (B, 2), ``ph_force`` (B, 2),
    ``ph_energy`` (B,) (+ ``ph_R``, ``ph_J`` (B, 4M, 4M), ``ph_grad_H`` (B, M, 4) when the layer's ``debug``).

    The physical state is the newest frame: robot q_0 = 0, p_0 = its robot-centric velocity, goal
    ``(dg, 0)``; agent n: q_n, p_n = its relative position and velocity (static obstacles have p = 0),
    radii from the observation. ``v_max = speed_fraction * v_pref``, the barrier's preferred social
    distance is the preference's ``social_distance``, and its ``passing_side`` drives the layer's U_side
    (humans only, static obstacles excluded; active when the layer's ``side_force`` > 0). Leading batch
    dims beyond one are flattened.
    """

    def __init__(self, layer: PortHamiltonianLayer, history: int) -> None:
        super().__init__()
        self.layer, self.history = layer, int(history)

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor, agent_feat: Tensor,
                preference: Tensor) -> tuple[Tensor, ...]:
        robot = last_frame(robot, self.history, 1)
        agents = last_frame(agents, self.history, 2)
        mask = last_frame(mask, self.history, 1)
        is_static = last_frame(is_static, self.history, 1)
        lead = robot.shape[:-1]
        robot, agents = robot.reshape(-1, robot.shape[-1]), agents.reshape(-1, *agents.shape[-2:])
        mask, feat = mask.reshape(-1, mask.shape[-1]).bool(), agent_feat.reshape(-1, *agent_feat.shape[-2:])
        preference = preference.reshape(-1, preference.shape[-1])
        is_static = is_static.reshape(-1, is_static.shape[-1]).bool()
        b = robot.shape[0]
        zero = robot.new_zeros(b, 1, 2)
        q = torch.cat([zero, agents[:, :, 0:2]], dim=1)
        p = torch.cat([robot[:, None, 4:6], agents[:, :, 2:4]], dim=1)
        radius = torch.cat([robot[:, 3:4], agents[:, :, 4]], dim=1)
        full_mask = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=mask.device), mask], dim=1)
        goal = torch.stack([robot[:, 0], torch.zeros_like(robot[:, 0])], dim=-1)
        v_max = robot[:, 1] * preference[:, 2]
        movers = torch.cat([full_mask[:, :1], mask & ~is_static], dim=1)  # the passing side applies to humans
        out = self.layer(q, p, radius, full_mask, feat, goal, v_max, preference[:, 0], preference[:, 1], movers)
        res = [out["action"].reshape(*lead, 2), out["force"].reshape(*lead, 2), out["energy"].reshape(lead)]
        if self.layer.debug:
            res += [out["R"].reshape(*lead, *out["R"].shape[1:]), out["J"].reshape(*lead, *out["J"].shape[1:]),
                    out["grad_H"].reshape(*lead, *out["grad_H"].shape[1:])]
        return tuple(res)


class AnchoredGaussianHead(GaussianHead):
    """``robot_feat`` (*b, d), ``ph_action`` (*b, A) -> ``loc``, ``scale`` (*b, A) (NaviSTAR+PH).

    ``loc = loc_bound * tanh((to_pre_tanh(ph_action) + mlp_loc) / loc_bound)``: the MLP's location
    output is a residual (its last layer starts near 0, out_gain 0.01), so the policy starts at the
    PH action. The scale is `GaussianHead`'s.
    """

    def __init__(self, low: Tensor, high: Tensor, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        self.register_buffer("low", low.clone())
        self.register_buffer("high", high.clone())

    def forward(self, robot_feat: Tensor, ph_action: Tensor) -> tuple[Tensor, Tensor]:  # type: ignore[override]
        return super().forward(robot_feat, to_pre_tanh(ph_action, self.low, self.high))


class LeapfrogStage(nn.Module):
    """``robot_feat`` (B, d), ``cond`` (B, c) [, ``ph_action`` (B, 2)] -> ``cand_actions`` (B, K, 2),
    ``led_mu`` (B, 2), ``led_logvar`` (B, 1), all in the pre-tanh space of the mixture policy.

    With a PH stage the initializer is anchored at ``to_pre_tanh(ph_action)``; without one
    (NaviSTAR+Diff) the head is unanchored. ``eps_loss_coeff`` weights `aux_loss`.
    """

    def __init__(self, head: LeapfrogHead, low: Tensor, high: Tensor, eps_loss_coeff: float = 1.0) -> None:
        super().__init__()
        if not eps_loss_coeff >= 0:
            raise ValueError(f"actor.eps_loss_coeff={eps_loss_coeff!r}: must be >= 0")
        self.head, self.eps_loss_coeff = head, float(eps_loss_coeff)
        self.register_buffer("low", low.clone())
        self.register_buffer("high", high.clone())

    def forward(self, robot_feat: Tensor, cond: Tensor, ph_action: Tensor | None = None) -> tuple[Tensor, ...]:
        anchor = None if ph_action is None else to_pre_tanh(ph_action, self.low, self.high)
        return self.head(robot_feat, cond, anchor)

    def aux_loss(self, action: Tensor, robot_feat: Tensor, cond: Tensor,
                 generator: torch.Generator | None = None) -> Tensor:
        """``eps_loss_coeff`` x the epsilon-MSE of the denoiser on the collected box actions (mapped to z, detached)."""
        x0 = to_pre_tanh(action.detach(), self.low, self.high)
        return self.eps_loss_coeff * self.head.eps_loss(x0, robot_feat, cond, generator)


class ScaleHead(nn.Module):
    """``robot_feat`` (*b, d) -> ``scale`` (*b, A) = `ScaleMap` of an MLP output (= init_scale when it is 0)."""

    def __init__(self, feat_dim: int, action_dim: int = 2, hidden: tuple[int, ...] = (64,),
                 init_scale: float = 0.5, min_scale: float = 0.01, max_scale: float | None = None) -> None:
        super().__init__()
        self.scale_map = ScaleMap(init_scale, min_scale, max_scale)
        self.mlp = make_mlp(feat_dim, hidden, action_dim, "tanh", out_gain=0.01)

    def forward(self, robot_feat: Tensor) -> Tensor:
        return self.scale_map(self.mlp(robot_feat))
