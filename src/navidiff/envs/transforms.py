"""Observation transforms of `CrowdNavEnv`: the robot-centric frame and the history window.

Both are stateless (everything they need travels in the tensordict), so they work batched, under
partial resets, in collectors and in `SerialEnv` / `ParallelEnv` workers.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from navidiff.keys import AGENT_MASK, AGENTS, AGENTS_RC, HIST, RESET, ROBOT_RC, ROBOT_STATE

ROBOT_RC_DIM = 9
AGENT_RC_DIM = 7


def _wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wraps angles to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def robot_centric(
    robot: torch.Tensor, agents: torch.Tensor, mask: torch.Tensor | None, use_heading: bool = True
) -> tuple[torch.Tensor, torch.Tensor]:
    """CrowdNav's rotated joint state, batched (see `RobotCentricTransform` for the layout).

    Args:
        robot: (..., 9) ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]`` in the world frame.
        agents: (..., N, 5) ``[px, py, vx, vy, radius]`` in the world frame.
        mask: (..., N) bool, False for padded agents (their output rows are zero); None = all real.
        use_heading: if False the heading is not observed (CrowdNav's holonomic robot): theta' = 0.

    Returns:
        robot_rc (..., 9) and agents_rc (..., N, 7).
    """
    p, v, radius = robot[..., 0:2], robot[..., 2:4], robot[..., 4:5]
    to_goal = robot[..., 5:7] - p
    rot = torch.atan2(to_goal[..., 1:2], to_goal[..., 0:1])  # (..., 1), goal direction becomes +x
    c, s = torch.cos(rot), torch.sin(rot)

    def rotate(xy: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        x, y = xy[..., 0:1], xy[..., 1:2]
        return torch.cat([x * c + y * s, y * c - x * s], dim=-1)

    dg = torch.linalg.vector_norm(to_goal, dim=-1, keepdim=True)
    theta = _wrap_angle(robot[..., 8:9] - rot) if use_heading else torch.zeros_like(rot)
    v_rc = rotate(v, c, s)
    speed = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    robot_rc = torch.cat(
        [dg, robot[..., 7:8], theta, radius, v_rc, torch.cos(theta), torch.sin(theta), speed], dim=-1
    )

    ca, sa = c.unsqueeze(-2), s.unsqueeze(-2)  # (..., 1, 1) broadcast over agents
    rel = agents[..., 0:2] - p.unsqueeze(-2)
    r_a = agents[..., 4:5]
    agents_rc = torch.cat(
        [
            rotate(rel, ca, sa),
            rotate(agents[..., 2:4], ca, sa),
            r_a,
            torch.linalg.vector_norm(rel, dim=-1, keepdim=True),
            r_a + radius.unsqueeze(-2),
        ],
        dim=-1,
    )
    if mask is not None:
        agents_rc = agents_rc * mask.unsqueeze(-1).to(agents_rc.dtype)
    return robot_rc, agents_rc


class RobotCentricTransform(Transform):
    """World-frame observation -> robot-centric frame (origin at the robot, +x towards the goal).

    in_keys: ``ROBOT_STATE`` (B, 9), ``AGENTS`` (B, N, 5), ``AGENT_MASK`` (B, N) (optional).
    out_keys: ``ROBOT_RC`` (B, 9), ``AGENTS_RC`` (B, N, 7).

    With ``rot = atan2(gy - py, gx - px)`` and ``R(-rot)`` the rotation into that frame:

    * ``ROBOT_RC = [dg, v_pref, theta', radius, vx', vy', cos theta', sin theta', |v|]``: distance
      to goal, preferred speed, heading relative to the goal direction wrapped to [-pi, pi)
      (0 when ``use_heading=False``, as CrowdNav does for holonomic robots), radius, rotated
      velocity, and three derived features (the first six are CrowdNav's rotated self state).
    * ``AGENTS_RC[..., i] = [px', py', vx', vy', radius_i, da_i, radius_sum_i]``: rotated relative
      position and velocity, radius, centre distance to the robot, ``radius + radius_i``
      (CrowdNav's rotated human state). Padded agents (mask False) are all-zero rows.
    """

    def __init__(self, use_heading: bool = True) -> None:
        super().__init__(in_keys=[ROBOT_STATE, AGENTS, AGENT_MASK], out_keys=[ROBOT_RC, AGENTS_RC])
        self.use_heading = use_heading

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        robot_rc, agents_rc = robot_centric(
            next_tensordict.get(ROBOT_STATE),
            next_tensordict.get(AGENTS),
            next_tensordict.get(AGENT_MASK, None),
            self.use_heading,
        )
        next_tensordict.set(ROBOT_RC, robot_rc)
        next_tensordict.set(AGENTS_RC, agents_rc)
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use (replay buffers, tests): same as in the env."""
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        robot, agents = observation_spec[ROBOT_STATE], observation_spec[AGENTS]
        observation_spec[ROBOT_RC] = Unbounded(
            shape=(*robot.shape[:-1], ROBOT_RC_DIM), dtype=robot.dtype, device=robot.device
        )
        observation_spec[AGENTS_RC] = Unbounded(
            shape=(*agents.shape[:-1], AGENT_RC_DIM), dtype=agents.dtype, device=agents.device
        )
        return observation_spec


def hist_key(key: NestedKey) -> tuple[str, ...]:
    """``key`` -> ``("hist", key)`` (nested keys are flattened under "hist")."""
    return (HIST, *key) if isinstance(key, tuple) else (HIST, key)


class HistoryTransform(Transform):
    """Sliding window of the last T frames of some observation keys, oldest first.

    in_keys: each key ``k`` of shape (B, *F).
    out_keys: ``("hist", k)`` of shape (B, T, *F); index T-1 is the current frame.

    At reset the window is filled with T copies of the reset frame (no zero padding, so every
    frame is a valid observation and models need no extra mask). Under a partial reset (``"_reset"``
    mask) only the masked envs are re-filled; the others keep their window. The window travels in
    the tensordict (no internal buffer): a step needs the previous ``("hist", k)`` in its input, as
    produced by `reset` / `step_mdp` / rollouts / collectors.
    """

    def __init__(self, T: int, in_keys: Sequence[NestedKey]) -> None:
        if T < 1:
            raise ValueError(f"HistoryTransform T={T}: the window needs at least 1 frame")
        in_keys = list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=[hist_key(k) for k in in_keys])
        self.T = int(T)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        d = next_tensordict.batch_dims
        for key, out_key in zip(self.in_keys, self.out_keys):
            frame = next_tensordict.get(key)
            prev = tensordict.get(out_key, None)
            if prev is None:
                raise KeyError(
                    f"HistoryTransform: {out_key} missing from the step input; pass the tensordict "
                    "returned by reset() / step_mdp() (the window travels in the tensordict)"
                )
            window = torch.cat([prev.narrow(d, 1, self.T - 1), frame.unsqueeze(d)], dim=d)
            next_tensordict.set(out_key, window)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        d = tensordict_reset.batch_dims
        reset = tensordict.get(RESET, None) if tensordict is not None else None
        for key, out_key in zip(self.in_keys, self.out_keys):
            frame = tensordict_reset.get(key).unsqueeze(d)
            window = frame.expand(*frame.shape[:d], self.T, *frame.shape[d + 1 :]).clone()
            old = tensordict.get(out_key, None) if reset is not None else None
            if old is not None:  # partial reset with the old window at hand (direct calls)
                m = reset.reshape(*window.shape[:d], *([1] * (window.ndim - d)))
                window = torch.where(m, window, old)
            # else TransformedEnv merges the non-reset rows back (torchrl _update_during_reset)
            tensordict_reset.set(out_key, window)
        return tensordict_reset

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            "HistoryTransform only runs inside an env (reset/step); store ('hist', key) instead"
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        d = len(observation_spec.shape)
        for key, out_key in zip(self.in_keys, self.out_keys):
            spec: TensorSpec = observation_spec[key]
            shape = spec.shape
            observation_spec[out_key] = spec.clone().unsqueeze(d).expand(*shape[:d], self.T, *shape[d:])
        return observation_spec
