"""ORCA robot: CrowdNav's ``ORCA`` robot policy on the batched RVO2 step of ``navidiff.sim.orca``.

Each control step the robot builds a fresh ORCA scene from its observation and keeps its own new
velocity (CrowdNav's ``ORCA.predict``, which rebuilds an RVO2 simulator every step):

- agent 0 is the robot: its position and observed velocity (the one applied during the last
  step), radius ``r + radius_inflation + safety_space``, max speed ``v_pref`` and preferred
  velocity ``d / |d|`` if ``|d| > 1`` else ``d`` with ``d = goal - position`` (unit speed far from
  the goal, as in CrowdNav; only ``v_pref`` caps it, so a robot with ``v_pref > 1`` still cruises
  at 1 m/s, and one with ``v_pref < 1`` is capped at ``v_pref``); within 1 m the preferred speed
  is the distance itself, so the robot slows down on its final metre;
- every real human and static obstacle is a neighbour with its observed position and velocity and
  radius ``r + radius_inflation + safety_space``; static obstacles have zero velocity and zero
  max speed; every neighbour has a zero preferred velocity (CrowdNav: goals are unknown).

ORCA assumes that every neighbour takes half of the avoidance; only the robot's row of the solve is
used, so when the robot is invisible the humans do not actually reciprocate (as in CrowdNav). A
neighbour's preferred velocity and max speed never enter the robot's row: only its position,
velocity and radius do.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from navidiff.policies.common import clamp_to_action_box
from navidiff.sim.orca import orca_step

__all__ = ["OrcaRobot", "orca_robot_action", "orca_robot_inputs"]


def orca_robot_inputs(
    robot_state: Tensor,
    agents: Tensor,
    agent_mask: Tensor,
    agent_is_static: Tensor,
    *,
    safety_space: float = 0.0,
    radius_inflation: float = 0.01,
    social_distance: Tensor | None = None,
    speed_fraction: Tensor | None = None,
) -> dict[str, Tensor]:
    """The ORCA scene of the robot (agent 0) and its observed neighbours (agents 1..N).

    Args:
        robot_state: (B, 9) ``[px, py, vx, vy, radius, gx, gy, v_pref, theta]``.
        agents: (B, N, 5) ``[px, py, vx, vy, radius]`` of humans and static obstacles.
        agent_mask: (B, N) bool, real agents.
        agent_is_static: (B, N) bool, static obstacles.
        safety_space: m, added to every radius given to ORCA.
        radius_inflation: m, CrowdNav's ``+ 0.01`` on every radius.
        social_distance: (B,) m, a preferred robot-human gap, or None: each radius grows by
            ``max(d / 2, safety_space)`` instead of ``safety_space`` (robot and neighbours both, so
            ORCA keeps the surfaces ~d apart).
        speed_fraction: (B,) or None: the robot's max speed is ``speed_fraction * v_pref``.

    Returns:
        the keyword arguments of :func:`navidiff.sim.orca.orca_step` without its parameters:
        ``positions``, ``velocities``, ``pref_velocities`` (B, N+1, 2), ``radius``, ``max_speed``
        (B, N+1) and ``mask`` (B, N+1) bool.
    """
    pad = radius_inflation + safety_space
    if social_distance is not None:  # a gap d between surfaces: each of the two radii grows by d / 2
        pad = radius_inflation + torch.clamp_min(0.5 * social_distance.to(robot_state), safety_space).unsqueeze(-1)
    pos_r, vel_r = robot_state[:, 0:2], robot_state[:, 2:4]
    d = robot_state[:, 5:7] - pos_r
    # d / |d| if |d| > 1 else d  ==  d / max(|d|, 1)
    pref_r = d / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(1.0)
    static = agent_is_static.unsqueeze(-1)
    vel_a = torch.where(static, 0.0, agents[..., 2:4])
    # A neighbour's max speed never enters the robot's row; its observed speed is a natural value.
    speed_a = torch.where(agent_is_static, 0.0, torch.linalg.vector_norm(vel_a, dim=-1))
    ones = agent_mask.new_ones((agent_mask.shape[0], 1))
    return {
        "positions": torch.cat((pos_r.unsqueeze(1), agents[..., 0:2]), 1),
        "velocities": torch.cat((vel_r.unsqueeze(1), vel_a), 1),
        "pref_velocities": torch.cat((pref_r.unsqueeze(1), torch.zeros_like(vel_a)), 1),
        "radius": torch.cat((robot_state[:, 4:5], agents[..., 4]), 1) + pad,
        "max_speed": torch.cat((robot_state[:, 7:8] if speed_fraction is None
                                else robot_state[:, 7:8] * speed_fraction.to(robot_state).unsqueeze(-1), speed_a), 1),
        "mask": torch.cat((ones, agent_mask), 1),
    }


def orca_robot_action(
    robot_state: Tensor,
    agents: Tensor,
    agent_mask: Tensor,
    agent_is_static: Tensor,
    *,
    time_step: float,
    safety_space: float = 0.0,
    radius_inflation: float = 0.01,
    neighbor_dist: float = 10.0,
    max_neighbors: int = -1,
    time_horizon: float = 5.0,
    backend: str = "torch",
    preference: Tensor | None = None,
) -> Tensor:
    """The robot's ORCA velocity (row 0 of one batched RVO2 step).

    Args:
        robot_state, agents, agent_mask, agent_is_static: as in :func:`orca_robot_inputs`.
        time_step: s, the env's control period (RVO2's simulator time step).
        safety_space, radius_inflation: m, see :func:`orca_robot_inputs`.
        neighbor_dist: m, neighbours strictly closer (centre to centre) are considered.
        max_neighbors: nearest neighbours considered, ``-1`` all.
        time_horizon: s, horizon of the velocity obstacles.
        backend: ORCA implementation, see :func:`navidiff.sim.orca.orca_step`.
        preference: (B, 3) ``[social_distance, passing_side, speed_fraction]`` or None; given, the
            social distance sets the ORCA margin and the speed fraction the max speed (see
            :func:`orca_robot_inputs`); ORCA has no notion of a passing side.

    Returns:
        action (B, 2) holonomic ``(vx, vy)`` with norm at most ``v_pref``, clamped to the action
        box ``[-v_pref, v_pref]^2`` so that float rounding never leaves the env's action spec.
    """
    scene = orca_robot_inputs(
        robot_state, agents, agent_mask, agent_is_static, safety_space=safety_space, radius_inflation=radius_inflation,
        social_distance=None if preference is None else preference[:, 0],
        speed_fraction=None if preference is None else preference[:, 2],
    )
    vel = orca_step(
        **scene,
        neighbor_dist=neighbor_dist,
        max_neighbors=max_neighbors,
        time_horizon=time_horizon,
        dt=time_step,
        backend=backend,
    )[:, 0]
    return clamp_to_action_box(vel, robot_state)


class OrcaRobot(nn.Module):
    """ORCA robot policy module (wrap it in a ``TensorDictModule``, see ``policies/factory.py``).

    in_keys: ``robot_state`` (B, 9), ``agents`` (B, N, 5), ``agent_mask`` (B, N),
    ``agent_is_static`` (B, N) -> out_keys: ``action`` (B, 2) holonomic ``(vx, vy)``.

    Args:
        time_step: s, the env's control period.
        safety_space: m, added to every ORCA radius (CrowdNav's robot ORCA: 0).
        radius_inflation: m, CrowdNav's ``+ 0.01`` on every ORCA radius.
        neighbor_dist: m, ORCA neighbour distance.
        max_neighbors: nearest neighbours considered, ``-1`` all.
        time_horizon: s, ORCA time horizon.
        backend: ORCA implementation (``torch`` | ``numba`` | ``auto``), resolved per call's device.
    """

    def __init__(
        self,
        time_step: float,
        *,
        safety_space: float = 0.0,
        radius_inflation: float = 0.01,
        neighbor_dist: float = 10.0,
        max_neighbors: int = -1,
        time_horizon: float = 5.0,
        backend: str = "auto",
    ) -> None:
        super().__init__()
        self.params = dict(
            time_step=float(time_step),
            safety_space=float(safety_space),
            radius_inflation=float(radius_inflation),
            neighbor_dist=float(neighbor_dist),
            max_neighbors=int(max_neighbors),
            time_horizon=float(time_horizon),
            backend=str(backend),
        )

    def forward(self, robot_state: Tensor, agents: Tensor, agent_mask: Tensor, agent_is_static: Tensor,
                preference: Tensor | None = None) -> Tensor:
        """(B, 9), (B, N, 5), (B, N), (B, N) [, preference (B, 3)] -> action (B, 2)."""
        return orca_robot_action(robot_state, agents, agent_mask, agent_is_static, preference=preference, **self.params)

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.params.items())
