"""The batched crowd simulator: reset, then one control step for ``B`` envs at once.

One :meth:`CrowdSim.step` (see docs/simulator.md, "Simulator step"):

a. robot velocity and heading from the action (``sim/kinematics.py``);
b. new human velocities from the configured policy (ORCA or social force), computed from the
   pre-step state; the robot is an extra agent only when ``robot.visible``; with ``replay`` the
   humans move onto their next recorded positions instead (``sim/replay.py``);
c. robot-agent boundary distance over the step (``sim/collision.py``);
d. positions ``p += v * dt``;
e. success (``|p_r - g_r| < r_r`` after the move), collision, timeout (truncation);
f. human goal re-draws (on arrival, and every ``goal_change_interval`` seconds; never in replay);
g. reward (``sim/rewards.py``).

Everything is plain torch on the device and dtype given at construction; randomness only comes
from the episode keys passed to :meth:`reset` / :meth:`step` (`navidiff.sim.rng`): an episode's scene
and its humans' goal changes depend on its key alone.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor

from navidiff import keys
from navidiff.sim.collision import pre_step_distance, swept_distance
from navidiff.sim.config import COLLISION_CHECKS, HUMAN_POLICIES, EnvConfig
from navidiff.sim.kinematics import robot_velocity
from navidiff.sim.orca import orca_step, resolve_backend
from navidiff.sim.orca_numba import crowd_velocities_numba
from navidiff.sim.replay import ReplayTracks, load_replay
from navidiff.sim.rewards import compute_reward
from navidiff.sim.rng import TAG, uniform
from navidiff.sim.scenarios import Scene, redraw_goals, sample_scene
from navidiff.sim.social_force import sf_step
from navidiff.sim.state import CrowdState
from navidiff.sim import step_numba
from navidiff.sim.scenarios_numba import use_fused


@dataclass
class StepResult:
    """Outcome of one step, all (B,).

    Attributes:
        reward: reward of the step (sim dtype).
        terminated: bool, collision or success.
        truncated: bool, time limit reached without a terminal event.
        event: int64, one of ``keys.EVENT_*``.
        d_min: minimum robot-agent boundary distance over the step (always the swept value,
            whatever ``collision_check`` is; ``+inf`` without real agents).
    """

    reward: Tensor
    terminated: Tensor
    truncated: Tensor
    event: Tensor
    d_min: Tensor


def _append_agent(crowd: tuple[Tensor, ...], extra: tuple[Tensor, ...]) -> tuple[Tensor, ...]:
    """Each crowd tensor (B, N, ...) with the matching per-env tensor (B, ...) appended as agent N."""
    return tuple(torch.cat((c, e.unsqueeze(1)), 1) for c, e in zip(crowd, extra))


class CrowdSim:
    """Batched crowd simulator of ``batch_size`` independent envs.

    Args:
        cfg: environment configuration.
        batch_size: number of envs ``B``.
        device: torch device of every tensor.
        dtype: floating dtype (float32 default, float64 on request).
        fused: the fused Numba pieces of the step (swept distance, goal-change decisions:
            `navidiff.sim.step_numba`); None = on CPU when numba is installed, False = the torch code
            (the reference, and the CUDA path).

    The current state is :attr:`state` (a :class:`CrowdState`); tests and tools may overwrite its
    tensors directly. Call :meth:`reset` before the first :meth:`step`.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        batch_size: int,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        fused: bool | None = None,
    ) -> None:
        if cfg.human_policy not in HUMAN_POLICIES:
            raise ValueError(f"env.human_policy={cfg.human_policy!r}: expected one of {HUMAN_POLICIES}")
        if cfg.collision_check not in COLLISION_CHECKS:
            raise ValueError(f"env.collision_check={cfg.collision_check!r}: expected one of {COLLISION_CHECKS}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype={dtype}: expected torch.float32 or torch.float64")
        self.cfg = cfg
        self.batch_size = int(batch_size)
        self.device = torch.device(device)
        self.dtype = dtype
        self.num_agents = cfg.num_agents
        self.dt = float(cfg.time_step)
        self.max_steps = cfg.max_steps
        self._orca_pad = cfg.orca.radius_inflation + cfg.orca.safety_space
        self.orca_backend = resolve_backend(cfg.orca.backend, self.device)  # errors name env.orca.backend
        self.state = CrowdState.zeros(self.batch_size, self.num_agents, self.device, dtype)
        self.fused = use_fused(fused, self.device, "step")  # errors name the device and numba
        self._started = False
        # replay: the recorded crowd, and each env's grid index into it (advanced by every step)
        self.replay: ReplayTracks | None = None
        if cfg.human_policy == "replay":
            self.replay = load_replay(cfg, self.device, dtype)
        self.replay_index = torch.zeros(self.batch_size, dtype=torch.long, device=self.device)

    # --- reset -----------------------------------------------------------------------------------
    def reset(self, key: Tensor, env_mask: Tensor | None = None) -> CrowdState:
        """Sample fresh scenes for the envs in ``env_mask`` (all envs when ``None``).

        Args:
            key: (k,) int64 episode keys of the envs to re-sample, in batch order (k = B without a mask,
                or before the first reset).
            env_mask: (B,) or (B, 1) bool; only these envs are re-sampled, the others keep their
                state bit for bit. Costs one host sync (which envs to sample).

        Returns:
            the new :attr:`state`.
        """
        if env_mask is None or not self._started:
            k, index = self.batch_size, None
        else:
            index = env_mask.reshape(self.batch_size).to(device=self.device, dtype=torch.bool).nonzero().squeeze(1)
            k = index.numel()
            if k == 0:
                return self.state
            if k == self.batch_size:
                index = None
        if key.shape != (k,):
            raise ValueError(f"CrowdSim.reset: key has shape {tuple(key.shape)}, expected ({k},): one episode key "
                             "per env to reset")
        key = key.to(self.device)
        if self.replay is None:
            sub = self._state_from_scene(sample_scene(key, self.cfg, self.dtype), k)
        else:
            scene, start, vel = self.replay.sample(key, self.cfg, self.dtype)
            sub = dataclasses.replace(self._state_from_scene(scene, k), vel=vel)
            self.replay_index = start if index is None else self.replay_index.index_copy(0, index, start)
        self.state = sub if index is None else self.state.scatter(index, sub)
        self._started = True
        return self.state

    def _state_from_scene(self, scene: Scene, k: int) -> CrowdState:
        robot = self.cfg.robot
        f = dict(device=self.device, dtype=self.dtype)
        pos = scene.pos.to(**f)
        if pos.shape[1] != self.num_agents:
            raise ValueError(f"sample_scene returned {pos.shape[1]} agents, expected env.num_agents={self.num_agents}")
        robot_goal, robot_theta = scene.robot_goal.to(**f), scene.robot_theta.to(**f)
        if robot.goal is not None:  # a fixed goal (a language command's place): the start stays the scene's
            robot_goal = torch.tensor(robot.goal, **f).expand(k, 2).clone()
            heading = robot_goal - scene.robot_pos.to(**f)
            robot_theta = torch.atan2(heading[:, 1], heading[:, 0])
        return CrowdState(
            robot_pos=scene.robot_pos.to(**f),
            robot_vel=torch.zeros(k, 2, **f),
            robot_goal=robot_goal,
            robot_theta=robot_theta,
            robot_radius=torch.full((k,), robot.radius, **f),
            robot_v_pref=torch.full((k,), robot.v_pref, **f),
            pos=pos,
            vel=torch.zeros_like(pos),
            goal=scene.goal.to(**f),
            radius=scene.radius.to(**f),
            v_pref=scene.v_pref.to(**f),
            mask=scene.mask.to(device=self.device, dtype=torch.bool),
            is_static=scene.is_static.to(device=self.device, dtype=torch.bool),
            step_count=torch.zeros(k, dtype=torch.long, device=self.device),
            goal_timer=torch.zeros(k, **f),
        )

    # --- step ------------------------------------------------------------------------------------
    def step(self, action: Tensor, key: Tensor) -> StepResult:
        """Advance every env by one control step.

        Args:
            action: (B, 2) robot command, ``(vx, vy)`` (holonomic) or ``(v, omega)`` (unicycle);
                out-of-range commands are clipped by the kinematics.
            key: (B,) int64 episode keys (used only when some human goal may be re-drawn).

        Returns:
            a :class:`StepResult`; :attr:`state` holds the post-step state.
        """
        cfg, s, dt = self.cfg, self.state, self.dt
        action = action.to(device=self.device, dtype=self.dtype)
        robot_vel, robot_theta = robot_velocity(cfg.robot, action, s.robot_v_pref, s.robot_theta, dt)
        crowd = None
        if self.replay is None:
            vel = self.human_velocities(s)
        else:
            self.replay_index, vel, crowd = self.replay.step(s, self.replay_index, cfg)

        swept = step_numba.swept_distance_fused if self.fused else swept_distance
        d_min = swept(s.robot_pos, robot_vel, s.robot_radius, s.pos, vel, s.radius, s.mask, dt)
        if cfg.collision_check == "swept":
            d_check = d_min
        else:
            d_check = pre_step_distance(s.robot_pos, s.robot_radius, s.pos, s.radius, s.mask)
        collided = d_check < 0

        robot_pos = s.robot_pos + robot_vel * dt
        pos = s.pos + vel * dt
        prev_dist = torch.linalg.vector_norm(s.robot_pos - s.robot_goal, dim=-1)
        dist = torch.linalg.vector_norm(robot_pos - s.robot_goal, dim=-1)
        success = (dist < s.robot_radius) & ~collided
        terminated = collided | success
        step_count = s.step_count + 1
        truncated = (step_count >= self.max_steps) & ~terminated
        # The three flags are mutually exclusive, so the codes add up.
        event = (
            collided.long() * keys.EVENT_COLLISION
            + success.long() * keys.EVENT_SUCCESS
            + truncated.long() * keys.EVENT_TIMEOUT
        )
        if crowd is None:
            goal, goal_timer = self._update_goals(key, step_count, s, pos, robot_pos, s.goal_timer + dt)
        else:
            goal, goal_timer = crowd["goal"], s.goal_timer + dt
        reward = compute_reward(
            cfg.reward, collided=collided, success=success, d_min=d_check, prev_dist=prev_dist, dist=dist, dt=dt
        )
        self.state = CrowdState(
            robot_pos=robot_pos,
            robot_vel=robot_vel,
            robot_goal=s.robot_goal,
            robot_theta=robot_theta,
            robot_radius=s.robot_radius,
            robot_v_pref=s.robot_v_pref,
            pos=pos,
            vel=vel,
            goal=goal,
            radius=s.radius,
            v_pref=s.v_pref,
            mask=s.mask,
            is_static=s.is_static,
            step_count=step_count,
            goal_timer=goal_timer,
        )
        if crowd is not None:  # the recorded crowd after the step (presence changes over time)
            self.state = dataclasses.replace(self.state, **crowd)
        return StepResult(reward=reward, terminated=terminated, truncated=truncated, event=event, d_min=d_min)

    def human_velocities(self, s: CrowdState) -> Tensor:
        """(B, N, 2) new velocities of humans from state ``s`` (zero for static and padded agents).

        The visible robot joins as one more agent with its current velocity; the velocity the
        policy computes for it is dropped.
        """
        cfg = self.cfg
        if self.replay is not None:
            raise RuntimeError("env.human_policy='replay': humans follow recorded tracks, they have no policy")
        n = s.num_agents
        moving = s.mask & ~s.is_static
        if n == 0:
            return torch.zeros_like(s.pos)
        visible = cfg.robot.visible
        always = torch.ones_like(s.mask[:, 0])  # the visible robot is always a real agent
        crowd = (s.pos, s.vel, s.radius, s.v_pref, s.mask)
        if visible:
            crowd = _append_agent(crowd, (s.robot_pos, s.robot_vel, s.robot_radius, s.robot_v_pref, always))
        pos, vel, radius, v_pref, mask = crowd
        o = cfg.orca
        orca_kw = dict(neighbor_dist=o.neighbor_dist, max_neighbors=o.max_neighbors, time_horizon=o.time_horizon,
                       dt=self.dt)
        if cfg.human_policy == "orca" and self.orca_backend == "numba":  # the torch lines below in one kernel
            return crowd_velocities_numba(pos, vel, s.goal, radius, self._orca_pad, v_pref, mask, moving, **orca_kw)
        if cfg.human_policy == "orca":
            d = s.goal - s.pos
            # d / |d| if |d| > 1 else d  ==  d / max(|d|, 1)
            pref = d / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(1.0)
            pref = torch.where(moving.unsqueeze(-1), pref, 0.0)
            if visible:  # the robot's preferred velocity is its current one
                pref = _append_agent((pref,), (s.robot_vel,))[0]
            new = orca_step(pos, vel, pref, radius + self._orca_pad, v_pref, mask, **orca_kw,
                            backend=self.orca_backend)
        else:
            goal = _append_agent((s.goal,), (s.robot_goal,))[0] if visible else s.goal
            sf = cfg.sf
            new = sf_step(pos, vel, goal, radius, v_pref, mask, A=sf.A, B=sf.B, KI=sf.KI, dt=self.dt)
        return torch.where(moving.unsqueeze(-1), new[:, :n], 0.0)

    def _update_goals(
        self, key: Tensor, step: Tensor, s: CrowdState, pos: Tensor, robot_pos: Tensor, timer: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Human goal re-draws after the move of step ``step`` (B,); returns the goals and the periodic timer.
        The draws of env b depend on (``key[b]``, ``step[b]``) alone."""
        cfg = self.cfg
        goal = s.goal
        if not (cfg.end_goal_change_prob > 0 or cfg.goal_change_interval > 0 and cfg.goal_change_prob > 0):
            return goal, timer
        key = key.to(self.device)
        if self.fused:  # the same decisions in one pass
            which, timer, count = step_numba.goal_flags_fused(key, step, pos, goal, s.radius, s.mask, s.is_static,
                                                              timer, cfg, self.dt)
        else:
            which, timer = self._goal_flags(key, step, s, pos, timer)
            count = 0 if which is None else int(which.sum())
        if count == 0:
            return goal, timer
        # redraw_goals returns a copy of goal with only the re-drawn rows changed, in goal's dtype
        return redraw_goals(key, step, cfg, pos, goal, s.radius, s.mask, s.is_static, which,
                            robot_pos=robot_pos, robot_goal=s.robot_goal), timer

    def _goal_flags(self, key: Tensor, step: Tensor, s: CrowdState, pos: Tensor, timer: Tensor
                    ) -> tuple[Tensor | None, Tensor]:
        """Which humans re-draw their goal (B, N) (None: no candidate at all) and the timer after the periodic
        reset, by torch ops (the reference of `step_numba.goal_flags_fused`)."""
        cfg = self.cfg
        moving = s.mask & ~s.is_static
        candidates = None
        arrived = periodic = None
        if cfg.end_goal_change_prob > 0:
            arrived = moving & (torch.linalg.vector_norm(pos - s.goal, dim=-1) < s.radius)
            candidates = arrived
        if cfg.goal_change_interval > 0 and cfg.goal_change_prob > 0:
            # Half a step of tolerance against float drift of the accumulated timer.
            tick = timer >= cfg.goal_change_interval - 0.5 * self.dt
            timer = torch.where(tick, 0.0, timer)
            periodic = moving & tick.unsqueeze(-1)
            candidates = periodic if candidates is None else candidates | periodic
        if candidates is None or not bool(candidates.any()):
            return None, timer
        u = uniform(key, (2, moving.shape[1]), self.dtype, TAG["goal_coin"], step).transpose(0, 1)
        which = torch.zeros_like(moving)
        if arrived is not None:
            which = which | (arrived & (u[0] < cfg.end_goal_change_prob))
        if periodic is not None:
            which = which | (periodic & (u[1] < cfg.goal_change_prob))
        return which, timer

    def distance_now(self) -> Tensor:
        """(B,) robot-agent boundary distance of the current state (used after a reset)."""
        s = self.state
        return pre_step_distance(s.robot_pos, s.robot_radius, s.pos, s.radius, s.mask)
