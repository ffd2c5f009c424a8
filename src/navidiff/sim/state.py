"""Batched state of the crowd simulator.

`CrowdState` holds every tensor that evolves during an episode, batch first: ``B`` envs, ``N``
humans plus static obstacles (padded with ``mask=False``). The robot is kept apart from the other
agents. The helpers write a subset of envs without Python loops over envs (partial resets).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class CrowdState:
    """Robot and crowd state of ``B`` envs.

    Attributes:
        robot_pos: (B, 2) robot position, m.
        robot_vel: (B, 2) robot velocity applied during the last step, m/s.
        robot_goal: (B, 2) robot goal, m.
        robot_theta: (B,) robot heading, rad.
        robot_radius: (B,) robot radius, m.
        robot_v_pref: (B,) robot preferred (and maximal) speed, m/s.
        pos: (B, N, 2) positions of humans and static obstacles.
        vel: (B, N, 2) their velocities during the last step (zero for static and padded agents).
        goal: (B, N, 2) their goals (a static obstacle's goal is its position).
        radius: (B, N) radii (zero for padded agents).
        v_pref: (B, N) preferred speeds (zero for static obstacles).
        mask: (B, N) bool, True for a real (non-padded) agent.
        is_static: (B, N) bool, True for a static obstacle.
        step_count: (B,) int64 control steps since the env's last reset.
        goal_timer: (B,) seconds since the env's last periodic human goal change (or reset).
    """

    robot_pos: Tensor
    robot_vel: Tensor
    robot_goal: Tensor
    robot_theta: Tensor
    robot_radius: Tensor
    robot_v_pref: Tensor
    pos: Tensor
    vel: Tensor
    goal: Tensor
    radius: Tensor
    v_pref: Tensor
    mask: Tensor
    is_static: Tensor
    step_count: Tensor
    goal_timer: Tensor

    @classmethod
    def zeros(
        cls,
        batch: int,
        num_agents: int,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> "CrowdState":
        """An all-zero state with every agent padded (``mask=False``)."""
        f = dict(device=device, dtype=dtype)
        b, n = batch, num_agents
        return cls(
            robot_pos=torch.zeros(b, 2, **f),
            robot_vel=torch.zeros(b, 2, **f),
            robot_goal=torch.zeros(b, 2, **f),
            robot_theta=torch.zeros(b, **f),
            robot_radius=torch.zeros(b, **f),
            robot_v_pref=torch.zeros(b, **f),
            pos=torch.zeros(b, n, 2, **f),
            vel=torch.zeros(b, n, 2, **f),
            goal=torch.zeros(b, n, 2, **f),
            radius=torch.zeros(b, n, **f),
            v_pref=torch.zeros(b, n, **f),
            mask=torch.zeros(b, n, dtype=torch.bool, device=device),
            is_static=torch.zeros(b, n, dtype=torch.bool, device=device),
            step_count=torch.zeros(b, dtype=torch.long, device=device),
            goal_timer=torch.zeros(b, **f),
        )

    @property
    def batch_size(self) -> int:
        """Number of envs ``B``."""
        return self.robot_pos.shape[0]

    @property
    def num_agents(self) -> int:
        """Number of agent slots ``N`` (humans + static obstacles, padded)."""
        return self.pos.shape[1]

    @property
    def device(self) -> torch.device:
        return self.robot_pos.device

    @property
    def dtype(self) -> torch.dtype:
        return self.robot_pos.dtype

    def tensors(self) -> dict[str, Tensor]:
        """Field name -> tensor (no copies)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def clone(self) -> "CrowdState":
        """Deep copy."""
        return CrowdState(**{k: v.clone() for k, v in self.tensors().items()})

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> "CrowdState":
        """Move to ``device`` and cast floating tensors to ``dtype`` (bool/int64 stay as they are)."""
        out = {}
        for k, v in self.tensors().items():
            cast = dtype if (dtype is not None and v.is_floating_point()) else v.dtype
            out[k] = v.to(device=device if device is not None else v.device, dtype=cast)
        return CrowdState(**out)

    def where(self, env_mask: Tensor, other: "CrowdState") -> "CrowdState":
        """Envs flagged in ``env_mask`` (B,) taken from ``other`` (same batch), the rest from self."""
        out = {}
        for k, mine in self.tensors().items():
            m = env_mask.view(-1, *([1] * (mine.dim() - 1)))
            out[k] = torch.where(m, getattr(other, k), mine)
        return CrowdState(**out)

    def scatter(self, index: Tensor, sub: "CrowdState") -> "CrowdState":
        """A copy with ``sub`` (batch ``k``) written into the envs ``index`` (k,) int64, one ``index_copy``
        per field (the tensors of self are left unchanged: earlier observations may hold them)."""
        return CrowdState(**{k: mine.index_copy(0, index, getattr(sub, k)) for k, mine in self.tensors().items()})
