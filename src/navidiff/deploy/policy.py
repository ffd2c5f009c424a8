"""`DeployPolicy`: a trained actor that acts from the bare env's world-frame observation.

The evaluation harness steps a bare `CrowdNavEnv` (world frame); `DeployPolicy` closes the gap:
`ObservationHistory` computes the same robot-centric frame and the same window as
`RobotCentricTransform` + `HistoryTransform`, keeping the window inside the module, the actor runs
in deterministic mode and `ActionToWorld` rotates its command. A run's ``policy.pt`` holds
``{"policy": DeployPolicy}``, which ``navidiff.eval.evaluate.load_policy`` (and
``recipes/evaluate.py checkpoint=...``) loads.
"""
from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navidiff.deploy.select import PreferenceSelect, SelectSettings, check_select
from navidiff.envs.action_frame import ACTION_FRAMES, ActionToWorld, action_frame_of
from navidiff.envs.speed_cap import SpeedCap, check_speed_cap
from navidiff.envs.transforms import hist_key, robot_centric
from navidiff.keys import (ACTION, AGENT_IS_STATIC, AGENT_MASK, AGENTS, AGENTS_RC, CAND_ACTIONS, PREFERENCE, ROBOT_RC,
                           ROBOT_STATE, STEP_COUNT)

__all__ = ["DeployPolicy", "ObservationHistory", "deploy_policy_of", "make_deploy_policy", "rebuild", "with_speed_cap"]

_FRAME_KEYS = (ROBOT_RC, AGENTS_RC, AGENT_MASK, AGENT_IS_STATIC)  # = envs.factory.HISTORY_KEYS


class ObservationHistory(nn.Module):
    """World-frame observation -> robot-centric frame and the last-T window, the window kept here.

    in: ``ROBOT_STATE`` (B, 9), ``AGENTS`` (B, N, 5), ``AGENT_MASK`` (B, N), ``AGENT_IS_STATIC``
    (B, N), ``STEP_COUNT`` (B,). out: ``ROBOT_RC`` (B, 9), ``AGENTS_RC`` (B, N, 7) and, if
    ``history > 0``, ``("hist", k)`` (B, T, ...) for those four keys, equal to what
    ``make_env(cfg)``'s transforms produce. An env at ``step_count == 0`` starts a fresh window (T
    copies of the frame); ``step_count`` one above the last call's shifts the window; the same
    ``step_count`` again replaces the newest frame (calling twice on one observation is harmless).
    A gap in ``step_count`` raises: the module must see every step of the rollout.

    Args:
        history: T, frames of the window (0: no window).
        use_heading: observe the heading (unicycle robots), as `RobotCentricTransform`.
    """

    def __init__(self, history: int, use_heading: bool = False) -> None:
        super().__init__()
        if history < 0:
            raise ValueError(f"history={history}: must be >= 0")
        self.history = int(history)
        self.use_heading = bool(use_heading)
        self._window: list[Tensor] | None = None
        self._step: Tensor | None = None

    def reset(self) -> None:
        """Forgets the window (the next call must be at ``step_count == 0``)."""
        self._window, self._step = None, None

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor,
                step_count: Tensor) -> tuple[Tensor, ...]:
        robot_rc, agents_rc = robot_centric(robot, agents, mask, self.use_heading)
        if self.history == 0:
            return robot_rc, agents_rc
        frames = (robot_rc, agents_rc, mask, is_static)
        step = step_count.reshape(-1).long()
        fresh = step == 0
        full = [f.unsqueeze(1).expand(f.shape[0], self.history, *f.shape[1:]) for f in frames]
        old = self._window
        if old is None or any(w.shape != f.shape for w, f in zip(old, full)):  # new batch size or agent count
            if not bool(fresh.all()):
                raise RuntimeError("ObservationHistory: a new batch must start at step_count 0 (a fresh reset)")
            windows = [w.clone() for w in full]
        else:
            same = step == self._step
            if not bool((fresh | same | (step == self._step + 1)).all()):
                raise RuntimeError("ObservationHistory: step_count skipped a step; the policy must see every step")
            windows = []
            for w, f, base in zip(old, frames, full):
                shifted = torch.cat([w[:, 1:], f.unsqueeze(1)], dim=1)
                replaced = torch.cat([w[:, :-1], f.unsqueeze(1)], dim=1)
                b = (-1, *([1] * (w.dim() - 1)))
                out = torch.where(same.view(b), replaced, shifted)
                windows.append(torch.where(fresh.view(b), base, out))
        self._window, self._step = windows, step.clone()
        return (robot_rc, agents_rc, *windows)


class DeployPolicy(TensorDictSequential):
    """``ObservationHistory``, the actor, [`PreferenceSelect`,] [`SpeedCap`,] then (robot-frame actions)
    ``ActionToWorld``; deterministic.

    Reads the bare env's world-frame observation and writes a world-frame ``keys.ACTION`` (and
    whatever the actor writes), so it runs in ``navidiff.eval.evaluate`` like any non-learned
    policy. One instance per rollout at a time (the window lives in the module).

    Args:
        actor: the trained actor (reads the robot-centric keys, writes ``ACTION``).
        history: T of the window the actor reads (0: the flat robot-centric keys).
        use_heading: observe the heading (unicycle robots).
        action_frame: ``robot`` (the actor commands robot-centric velocities) or ``world``.
        exploration: the actor's exploration type (deterministic: the Gaussian actor's squashed median,
            the diffusion actor's medoid candidate).
        speed_cap: cap the command at the preference's ``speed_fraction * v_pref`` (``navidiff.envs.speed_cap``;
            on for a run's ``speed_cap`` ``deploy`` or ``train``).
        select: `SelectSettings` of the deploy-time preference selection (``select``, `navidiff.deploy.select`);
            None or mode ``none``: the actor's own action. Holonomic robot-frame actors only.
    """

    def __init__(self, actor: TensorDictModule, history: int, use_heading: bool = False,
                 action_frame: str = "robot",
                 exploration: ExplorationType = ExplorationType.DETERMINISTIC, speed_cap: bool = False,
                 select: SelectSettings | None = None) -> None:
        if action_frame not in ACTION_FRAMES:
            raise ValueError(f"action_frame={action_frame!r}: allowed: {', '.join(ACTION_FRAMES)}")
        obs = ObservationHistory(history, use_heading)
        out_keys = [ROBOT_RC, AGENTS_RC] + ([hist_key(k) for k in _FRAME_KEYS] if history > 0 else [])
        frames = TensorDictModule(obs, in_keys=[ROBOT_STATE, AGENTS, AGENT_MASK, AGENT_IS_STATIC, STEP_COUNT],
                                  out_keys=out_keys)
        modules = [frames, actor]
        if select is not None and select.on:
            modules.append(_select_module(actor, select, use_heading, action_frame, speed_cap))
        if speed_cap:
            modules.append(TensorDictModule(SpeedCap(use_heading), in_keys=[ACTION, ROBOT_STATE, PREFERENCE],
                                            out_keys=[ACTION]))
        if action_frame == "robot":
            modules.append(TensorDictModule(ActionToWorld(), in_keys=[ACTION, ROBOT_STATE], out_keys=[ACTION]))
        super().__init__(*modules)
        self.exploration = exploration

    @property
    def action_frame(self) -> str:
        """``robot`` when the last module rotates the command to the world frame, else ``world``."""
        return "robot" if isinstance(self.module[-1].module, ActionToWorld) else "world"

    @property
    def speed_cap(self) -> bool:
        """Whether the command is capped at the preference's speed (`SpeedCap`)."""
        return any(isinstance(m.module, SpeedCap) for m in self.module[2:])

    @property
    def select(self) -> SelectSettings:
        """The settings of its `PreferenceSelect` (mode ``none`` without one, as policies saved before it)."""
        found = [m.module for m in self.module[2:] if isinstance(m.module, PreferenceSelect)]
        return found[0].settings if found else SelectSettings()

    def forward(self, tensordict: TensorDictBase, *args: Any, **kwargs: Any) -> TensorDictBase:
        with set_exploration_type(self.exploration), torch.no_grad():
            return super().forward(tensordict, *args, **kwargs)

    def reset(self) -> None:
        """Forgets the observation window."""
        self.module[0].module.reset()


def _select_module(actor: TensorDictModule, select: SelectSettings, use_heading: bool, action_frame: str,
                   speed_cap: bool) -> TensorDictModule:
    """The `PreferenceSelect` stage for ``actor`` (its action box and candidates); raises where it has no meaning."""
    if use_heading or action_frame != "robot":
        raise ValueError(f"select.mode={select.mode!r}: the preference selection scores robot-frame velocity "
                         "commands of a holonomic robot (env.robot.kinematics=holonomic, action_frame=robot); "
                         "use select.mode=none here")
    dist = actor.module[-1]
    kwargs = getattr(dist, "distribution_kwargs", None) or {}
    if "low" not in kwargs or "high" not in kwargs:
        raise ValueError(f"select.mode={select.mode!r}: the actor has no action box (distribution_kwargs low / high); "
                         "use select.mode=none")
    from navidiff.models.mixture import UniformTanhMixture

    mixture = getattr(dist, "distribution_class", None) is UniformTanhMixture
    in_keys = [ACTION] + ([CAND_ACTIONS] if mixture else []) + [AGENTS_RC, AGENT_MASK, AGENT_IS_STATIC, ROBOT_RC,
                                                                   PREFERENCE]
    return TensorDictModule(PreferenceSelect(select, kwargs["low"], kwargs["high"], mixture, speed_cap),
                            in_keys=in_keys, out_keys=[ACTION])


def make_deploy_policy(actor: TensorDictModule, history: int, kinematics: str = "holonomic",
                       action_frame: str = "robot", speed_cap: bool = False,
                       select: SelectSettings | None = None) -> DeployPolicy:
    """The actor wrapped for bare-env evaluation; ``kinematics`` as ``env.robot.kinematics``."""
    return DeployPolicy(actor, history, use_heading=kinematics == "unicycle",
                        action_frame=action_frame_of(action_frame, kinematics), speed_cap=speed_cap, select=select)


def deploy_policy_of(actor: TensorDictModule, cfg: Any) -> DeployPolicy:
    """`make_deploy_policy` with a run config's ``history``, ``env.robot.kinematics``, ``action_frame``,
    ``speed_cap`` and ``select`` (absent in configs before them: off)."""
    return make_deploy_policy(actor, int(cfg.history), str(cfg.env.robot.kinematics), str(cfg.action_frame),
                              check_speed_cap(cfg.get("speed_cap")) != "none", check_select(cfg.get("select")))


def rebuild(policy: DeployPolicy, speed_cap: bool | None = None, select: SelectSettings | None = None) -> DeployPolicy:
    """``policy`` itself when neither ``speed_cap`` nor ``select`` (None: as saved) changes it, else a DeployPolicy of
    the same actor, window, heading, frame and exploration with them."""
    cap = policy.speed_cap if speed_cap is None else bool(speed_cap)
    sel = policy.select if select is None else select
    if cap == policy.speed_cap and sel == policy.select:
        return policy
    obs = policy.module[0].module
    return DeployPolicy(policy.module[1], obs.history, obs.use_heading, policy.action_frame, policy.exploration,
                        speed_cap=cap, select=sel)


def with_speed_cap(policy: DeployPolicy, speed_cap: bool) -> DeployPolicy:
    """``policy`` itself when its `DeployPolicy.speed_cap` is ``speed_cap``, else a DeployPolicy of the same actor,
    window, heading, frame and exploration with the cap added or taken out (``eval.speed_cap``)."""
    return rebuild(policy, speed_cap=bool(speed_cap))
