"""`Planner`: a trained policy acting from raw person detections, one robot, one call per control step.

``Planner.act(robot_state, detections, goal, preferences)`` -> ``(vx, vy)`` (world frame; ``(v, omega)``
for a unicycle robot). Each call builds the bare env's world-frame observation and runs the policy:

* **crowd size**: the policy has ``N`` agent slots (``env.num_humans + env.num_static`` of the config
  it was trained on; its encoder masks padded slots). With P people (and S static obstacles) the
  N entities nearest to the robot centre are observed, the other slots are padding (mask False);
  P = 0 is allowed;
* **slot stability**: the history window is per slot, so a person keeps its slot while observed.
  A newcomer takes the lowest slot that was already empty at the previous call (as the replay env
  does: a slot stays empty for one step between two people), else the lowest slot freed now;
* **velocities**: when detections carry none they are estimated: detections are matched to the
  previous call's by nearest neighbour within ``gate`` metres (greedy, closest pairs first,
  one-to-one; or by the caller's track ``ids``), velocity = displacement / ``dt``, 0 for a new track;
* **history**: the step counter starts at 0 after `reset` and grows by 1 per call, so the policy's
  window (`ObservationHistory`) sees every call as one env step; call at the config's ``time_step``.

The policy is a `DeployPolicy` (``policy.pt``, run eagerly: exactly the evaluation pipeline) or an
export of `navidiff.deploy.export` (the same window in Python, the exported `PolicyCore` after it).
Single robot (batch 1), float32; torch's thread count is the caller's.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Hashable, Mapping, Sequence

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torch import Tensor

from navidiff import keys
from navidiff.files import read_file
from navidiff.deploy.export import ExportedPolicy, export_policy, load_exported, make_example_inputs
from navidiff.deploy.policy import DeployPolicy, ObservationHistory, deploy_policy_of
from navidiff.envs.action_frame import robot_to_world
from navidiff.envs.speed_cap import SpeedCap
from navidiff.sim.config import EnvConfig
from navidiff.sim.validate import check_preference
from navidiff.sim.kinematics import holonomic

__all__ = ["NearestNeighbourTracker", "Planner", "PlannerSettings", "SlotAssigner", "command_warnings", "reads_preference"]


@dataclass(frozen=True)
class PlannerSettings:
    """What the Planner takes from the training config (``env`` node) and the policy."""

    time_step: float  # s, control period = default dt of the velocity estimate
    robot_radius: float  # m, used when robot_state carries no radius
    v_pref: float  # m/s, robot speed limit (observed, and the clip of the command)
    human_radius: float  # m, used when detections carry no radius
    kinematics: str  # holonomic | unicycle
    max_angular_speed: float  # rad/s, unicycle clip
    n_agents: int  # N, agent slots of the policy
    preference: tuple[float, float, float]  # default [social_distance, side, speed_fraction] (the env's fixed one)
    # what the policy was trained on: ((distance lo, hi) m, sides, (speed fraction lo, hi)); None: unknown
    trained_preference: tuple | None = None

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | DictConfig) -> "PlannerSettings":
        """From a run's composed config (``policy.pt["config"]``, ``config.yaml``) or its ``env`` node."""
        if isinstance(config, DictConfig):
            config = OmegaConf.to_container(config, resolve=True)
        env = EnvConfig.from_dict(config["env"] if "env" in config else config)
        pr = env.preference
        trained = ((float(pr.social_distance_range[0]), float(pr.social_distance_range[1])),
                   tuple(int(v) for v in pr.sides),
                   (float(pr.speed_fraction_range[0]), float(pr.speed_fraction_range[1])))
        return cls(float(env.time_step), float(env.robot.radius), float(env.robot.v_pref), float(env.human_radius),
                   str(env.robot.kinematics), float(env.robot.max_angular_speed), int(env.num_agents),
                   (float(pr.social_distance_range[0]), float(pr.sides[0]), float(pr.speed_fraction_range[0])), trained)

    def outside_training(self, preference: Sequence[float]) -> list[str]:
        """The entries of ``preference`` outside what the policy was trained on, as readable phrases."""
        if self.trained_preference is None:
            return []
        (d_lo, d_hi), sides, (f_lo, f_hi) = self.trained_preference
        d, side, f = (float(v) for v in preference)
        out = []
        if not d_lo - 1e-6 <= d <= d_hi + 1e-6:
            out.append(f"social_distance {d:g} m (trained on {d_lo:g}-{d_hi:g} m)")
        if int(round(side)) not in [int(v) for v in sides]:
            out.append(f"passing_side {int(round(side)):+d} (trained on {sorted(int(v) for v in sides)})")
        if not f_lo - 1e-6 <= f <= f_hi + 1e-6:
            out.append(f"speed_fraction {f:g} (trained on {f_lo:g}-{f_hi:g})")
        return out


def reads_preference(policy: Any) -> bool | None:
    """Whether a policy reads ``preference`` (a module inside it has it as an input); None when unknown (an
    export without that record)."""
    if isinstance(policy, ExportedPolicy):
        value = policy.meta.get("reads_preference")
        return None if value is None else bool(value)
    from tensordict.nn import TensorDictModuleBase

    return any(keys.PREFERENCE in getattr(m, "in_keys", ()) for m in policy.modules()
               if isinstance(m, TensorDictModuleBase))


def command_warnings(policy: Any, settings: PlannerSettings | None, command: Any,
                     preference: Sequence[float]) -> list[str]:
    """Why a command's preference will not be followed as asked (none when it mentions no preference): the
    policy does not read ``preference`` (`reads_preference`), or a value lies outside ``settings``' training
    ranges (`PlannerSettings.outside_training`; ``settings`` None: unknown)."""
    if all(v is None for v in (command.social_distance, command.passing_side, command.speed_fraction)):
        return []
    out = []
    if reads_preference(policy) is False:
        out.append(f"this policy does not read the preference: {command.text!r} sets only its goal "
                   "(a NaviDIFF policy follows distance, side and speed)")
    outside = [] if settings is None else settings.outside_training(preference)
    if outside:
        out.append("outside what the policy was trained on: " + "; ".join(outside))
    return out


class NearestNeighbourTracker:
    """Identities and velocities of point detections from consecutive calls.

    ``update(positions (P, 2), dt, ids=None)`` -> (track ids (P,), velocities (P, 2)). Without ``ids``
    a detection continues the previous call's detection it is matched to: pairs are taken closest
    first, one-to-one, while closer than ``gate`` m; unmatched detections start new tracks. A track
    not detected in a call ends. Velocity = (position - previous position) / dt, 0 for a new track.
    """

    def __init__(self, gate: float = 1.0) -> None:
        if not gate > 0:
            raise ValueError(f"gate={gate}: must be > 0 (metres)")
        self.gate = float(gate)
        self.reset()

    def reset(self) -> None:
        """Forgets every track."""
        self._pos = np.zeros((0, 2))
        self._ids: list[Hashable] = []
        self._next = 0

    def update(self, positions: np.ndarray, dt: float, ids: Sequence[Hashable] | None = None
               ) -> tuple[list[Hashable], np.ndarray]:
        if not dt > 0:
            raise ValueError(f"dt={dt}: the time since the previous call must be > 0 (seconds)")
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        prev = np.full(pos.shape, np.nan)
        if ids is not None:
            if len(ids) != len(pos):
                raise ValueError(f"ids: {len(ids)} ids for {len(pos)} detections")
            where = {k: i for i, k in enumerate(self._ids)}
            track = [("id", k) for k in ids]
            for i, k in enumerate(track):
                if k in where:
                    prev[i] = self._pos[where[k]]
        else:
            track = [None] * len(pos)
            if len(pos) and len(self._pos):
                d = np.linalg.norm(pos[:, None] - self._pos[None], axis=-1)
                free_i, free_j = np.ones(len(pos), bool), np.ones(len(self._pos), bool)
                for flat in np.argsort(d, axis=None, kind="stable"):
                    i, j = divmod(int(flat), d.shape[1])
                    if d[i, j] >= self.gate:
                        break
                    if free_i[i] and free_j[j]:
                        free_i[i] = free_j[j] = False
                        track[i], prev[i] = self._ids[j], self._pos[j]
            for i, t in enumerate(track):
                if t is None:
                    track[i], self._next = ("nn", self._next), self._next + 1
        vel = np.where(np.isnan(prev), 0.0, (pos - np.nan_to_num(prev)) / float(dt))
        self._pos, self._ids = pos, list(track)
        return track, vel


class SlotAssigner:
    """Entities -> the policy's N slots: the N nearest, each keeping its slot while selected.

    ``assign(ids, distances)`` -> slot per entity (-1: not observed). Ties in distance go to the
    earlier entity; newcomers (in input order) take the lowest slot empty since before this call, else
    the lowest slot freed by this call.
    """

    def __init__(self, n_slots: int) -> None:
        self.n = int(n_slots)
        self.reset()

    def reset(self) -> None:
        self._slot_of: dict[Hashable, int] = {}
        self._empty_since = [-1] * self.n  # call index from which a slot is empty
        self._call = 0

    def assign(self, ids: Sequence[Hashable], distances: np.ndarray) -> np.ndarray:
        chosen = sorted(np.argsort(np.asarray(distances), kind="stable")[: self.n].tolist())
        keep = {ids[i]: self._slot_of[ids[i]] for i in chosen if ids[i] in self._slot_of}
        for k, s in self._slot_of.items():
            if k not in keep:
                self._empty_since[s] = self._call
        used = set(keep.values())
        slots = np.full(len(ids), -1, dtype=np.int64)
        for i in chosen:
            if ids[i] in keep:
                slots[i] = keep[ids[i]]
                continue
            free = [s for s in range(self.n) if s not in used]
            gapped = [s for s in free if self._empty_since[s] < self._call]
            s = (gapped or free)[0]
            used.add(s)
            keep[ids[i]] = slots[i] = s
        self._slot_of, self._call = keep, self._call + 1
        return slots


def _rows(x: Any, widths: Sequence[int], name: str) -> np.ndarray:
    a = np.zeros((0, widths[0])) if x is None else np.asarray(x, dtype=np.float64)
    a = a.reshape(0, widths[0]) if a.size == 0 else a
    if a.ndim != 2 or a.shape[1] not in widths:
        raise ValueError(f"{name}: expected shape (P, {' | '.join(map(str, widths))}), got {a.shape}")
    _finite(name, a)
    return a


def _finite(name: str, a: np.ndarray) -> None:
    """NaN / inf never reach the policy (it would command NaN): the field and the first bad entry are named."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: non-finite value {float(a[idx])} at index {idx}; every entry must be a finite number")


class Planner:
    """A trained policy on raw detections (see the module docstring for the crowd-size, slot and velocity rules).

    Args:
        policy: a `DeployPolicy` (eager) or an `ExportedPolicy` (`load_exported`).
        config: the run's composed config (or its ``env`` node) or `PlannerSettings`; None only for an
            export that carries its settings.
        slots: agent slots N (default: the config's ``num_humans + num_static``, fixed by an export).
        gate: m, matching gate of the velocity estimate. clip: clip the command as the simulator does
            (holonomic: to the ``v_pref`` disc; unicycle: v to [0, v_pref], |omega| to the max rate).
    """

    def __init__(self, policy: DeployPolicy | ExportedPolicy, config: Any = None, *, slots: int | None = None,
                 gate: float = 1.0, clip: bool = True) -> None:
        if config is None and isinstance(policy, ExportedPolicy) and "planner" in policy.meta:
            stored = policy.meta["planner"]
            trained = stored.get("trained_preference")
            config = PlannerSettings(**{**stored, "preference": tuple(stored["preference"]),
                                        "trained_preference": None if trained is None else
                                        (tuple(trained[0]), tuple(trained[1]), tuple(trained[2]))})
        if config is None:
            raise ValueError("Planner: pass config (the run's config dict) for this policy")
        self.settings = config if isinstance(config, PlannerSettings) else PlannerSettings.from_config(config)
        self.policy, self.clip = policy, bool(clip)
        if isinstance(policy, DeployPolicy):
            self.history, self.slots = policy.module[0].module.history, int(slots or self.settings.n_agents)
            self._obs, self._rotate, self._cap = None, False, None
        elif isinstance(policy, ExportedPolicy):
            if slots is not None and int(slots) != policy.n_agents:
                raise ValueError(f"slots={slots}: this export has {policy.n_agents} slots (export again to change)")
            self.history, self.slots = policy.history, policy.n_agents
            self._obs = ObservationHistory(policy.history, bool(policy.meta["use_heading"]))
            self._rotate = policy.meta["action_frame"] == "robot"
            self._cap = SpeedCap(bool(policy.meta["use_heading"])) if policy.meta.get("speed_cap") else None
        else:
            raise TypeError(f"Planner: policy must be a DeployPolicy or an ExportedPolicy, got {type(policy).__name__}")
        self.tracker, self.assigner = NearestNeighbourTracker(gate), SlotAssigner(self.slots)
        self.last_observation: dict[str, Any] = {}
        self.goal: tuple[float, float] | None = None  # set by `command`, used when act() gets no goal
        self.preference: tuple[float, float, float] = tuple(self.settings.preference)  # set by `command`
        self.reset()

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def from_checkpoint(cls, path: str | Path, config: Any = None, **kwargs: Any) -> "Planner":
        """From a run's ``policy.pt`` ({"policy", "config"}), or a training ``checkpoint.pt`` (actor rebuilt)."""
        path = Path(path)
        obj = read_file(path, "checkpoint")
        stored = obj.get("config") if isinstance(obj, Mapping) else None
        config = stored if config is None else config
        if config is None:
            raise ValueError(f"checkpoint {str(path)!r} stores no config: pass config=")
        if isinstance(obj, Mapping) and isinstance(obj.get("policy"), DeployPolicy):
            policy = obj["policy"]
        elif isinstance(obj, DeployPolicy):
            policy = obj
        elif isinstance(obj, Mapping) and "actor" in obj:
            policy = _rebuild(obj["actor"], config)
        else:
            raise TypeError(f"checkpoint {str(path)!r}: neither a policy.pt nor a training checkpoint.pt")
        return cls(policy, config, **kwargs)

    @classmethod
    def from_exported(cls, path: str | Path, config: Any = None, **kwargs: Any) -> "Planner":
        """From `export_policy`'s file; ``config`` defaults to the settings stored in it by `Planner.export`."""
        return cls(load_exported(path), config, **kwargs)

    def export(self, path: str | Path) -> Path:
        """Exports this Planner's DeployPolicy with its slot count and settings (see `navidiff.deploy.export`)."""
        if not isinstance(self.policy, DeployPolicy):
            raise TypeError("Planner.export: this Planner already runs an export")
        return export_policy(self.policy, make_example_inputs(self.history, self.slots), path,
                             metadata={"planner": {**asdict(self.settings), "n_agents": self.slots},
                                       "reads_preference": reads_preference(self.policy)})

    # --- acting ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """New episode or goal: step counter 0, fresh window, tracks and slots forgotten."""
        self._step = 0
        self.tracker.reset()
        self.assigner.reset()
        (self.policy if self._obs is None else self._obs).reset()

    def command(self, command: Any, parser: Any = None) -> Any:
        """Sets the goal and preference of the following `act` calls from a `navidiff.language.Command` or
        its text (parsed by ``parser``, default `navidiff.language.make_parser()`: the rule parser and
        conf/language/places.yaml). Unmentioned preference entries take the config's; a command without a
        goal keeps the current one. Warns (`UserWarning`) when the policy does not read the preference
        (NaviSTAR and the baselines: the command then only sets the goal) and when a value lies outside
        the range the policy was trained on. Raises `CommandError` for text it cannot parse. Returns the
        parsed command.
        """
        import warnings

        from navidiff.language import Command, make_parser

        if isinstance(command, str):
            command = (parser if parser is not None else make_parser()).parse(command)
        if not isinstance(command, Command):
            raise TypeError(f"Planner.command: a Command or its text, got {type(command).__name__}")
        pref = tuple(command.to_preference(self.settings.preference))
        for reason in command_warnings(self.policy, self.settings, command, pref):
            warnings.warn(f"Planner.command: {reason}", UserWarning, stacklevel=2)
        if command.goal is not None:
            self.goal = (float(command.goal[0]), float(command.goal[1]))
        self.preference = pref
        return command

    def act(self, robot_state: Mapping[str, float] | Sequence[float] | np.ndarray, detections: Any,
            goal: Sequence[float] | None = None, preferences: Sequence[float] | None = None, static: Any = None, *,
            dt: float | None = None, ids: Sequence[Hashable] | None = None) -> tuple[float, float]:
        """One control step -> the command ``(vx, vy)`` in the world frame (unicycle: ``(v, omega)``).

        Args:
            robot_state: ``(px, py, vx, vy[, radius[, theta]])`` or a dict with those names (and
                optionally ``v_pref``), world frame; radius defaults to the config's.
            detections: people, (P, 2) positions, (P, 3) positions + radius, (P, 4) + velocities,
                (P, 5) + velocities + radius; None or empty for nobody.
            goal: ``(gx, gy)``; None: the last `command`'s. preferences: ``(social_distance, side,
                speed_fraction)``; None: the last `command`'s, else the config's.
            static: static obstacles, (S, 2) positions or (S, 3) + radius (zero velocity).
            dt: s since the previous call, for the velocity estimate (default: the config's time_step).
            ids: the tracker's identity of each detection (matching by id instead of nearest neighbour).
        """
        st = self.settings
        if goal is None:
            if self.goal is None:
                raise ValueError("Planner.act: no goal: pass goal=(gx, gy) or give one with Planner.command(...)")
            goal = self.goal
        robot = self._robot(robot_state, goal)
        people = _rows(detections, (2, 3, 4, 5), "detections")
        obst = _rows(static, (2, 3), "static")
        track, est = self.tracker.update(people[:, :2], st.time_step if dt is None else dt, ids)
        vel = people[:, 2:4] if people.shape[1] >= 4 else est
        rad = people[:, -1] if people.shape[1] in (3, 5) else np.full(len(people), st.human_radius)
        o_rad = obst[:, 2] if obst.shape[1] == 3 else np.full(len(obst), st.human_radius)
        rows = np.concatenate([np.concatenate([people[:, :2], vel, rad[:, None]], 1),
                               np.concatenate([obst[:, :2], np.zeros((len(obst), 2)), o_rad[:, None]], 1)])
        ids_all = list(track) + [("static", i) for i in range(len(obst))]
        slots = self.assigner.assign(ids_all, np.linalg.norm(rows[:, :2] - robot[:2], axis=-1))
        agents = np.zeros((self.slots, 5))
        mask, is_static = np.zeros(self.slots, bool), np.zeros(self.slots, bool)
        seen = slots >= 0
        agents[slots[seen]], mask[slots[seen]] = rows[seen], True
        is_static[slots[seen]] = np.arange(len(rows))[seen] >= len(people)
        pref = self.preference if preferences is None else check_preference(preferences)
        obs = {keys.ROBOT_STATE: torch.tensor(robot, dtype=torch.float32).unsqueeze(0),
               keys.AGENTS: torch.tensor(agents, dtype=torch.float32).unsqueeze(0),
               keys.AGENT_MASK: torch.from_numpy(mask).unsqueeze(0),
               keys.AGENT_IS_STATIC: torch.from_numpy(is_static).unsqueeze(0),
               keys.PREFERENCE: torch.tensor([pref], dtype=torch.float32),
               keys.STEP_COUNT: torch.tensor([self._step], dtype=torch.int64)}
        action = self._run(obs)
        self._step += 1
        self.last_observation = {**obs, "slots": slots, "velocities": vel, keys.ACTION: action}
        return float(action[0, 0]), float(action[0, 1])

    def _robot(self, state: Any, goal: Sequence[float]) -> np.ndarray:
        st = self.settings
        if isinstance(state, Mapping):
            get = lambda k, d=None: float(state[k]) if k in state else d  # noqa: E731
            px, py, vx, vy = (get(k) for k in ("px", "py", "vx", "vy"))
            if None in (px, py, vx, vy):
                raise ValueError(f"robot_state: a dict needs px, py, vx, vy; got {sorted(state)}")
            radius, theta, v_pref = get("radius", st.robot_radius), get("theta"), get("v_pref", st.v_pref)
        else:
            s = np.asarray(state, dtype=np.float64).reshape(-1)
            if not 4 <= s.size <= 6:
                raise ValueError(f"robot_state: expected (px, py, vx, vy[, radius[, theta]]), got {s.size} values")
            px, py, vx, vy = s[:4]
            radius = s[4] if s.size > 4 else st.robot_radius
            theta, v_pref = (s[5] if s.size > 5 else None), st.v_pref
        if theta is None:
            if st.kinematics == "unicycle":
                raise ValueError("robot_state: a unicycle robot needs its heading theta")
            theta = 0.0  # a holonomic policy does not observe the heading
        g = np.asarray(goal, dtype=np.float64).reshape(-1)
        if g.size != 2:
            raise ValueError(f"goal: expected (gx, gy), got {g.size} values")
        _finite("goal", g)
        state_row = np.array([px, py, vx, vy, radius, v_pref, theta], dtype=np.float64)
        _finite("robot_state", state_row)
        return np.array([px, py, vx, vy, radius, g[0], g[1], v_pref, theta], dtype=np.float64)

    def _run(self, obs: dict[str, Tensor]) -> Tensor:
        if self._obs is None:
            action = self.policy(TensorDict(obs, batch_size=[1]))[keys.ACTION]
        else:
            robot = obs[keys.ROBOT_STATE]
            with torch.no_grad():
                out = self._obs(robot, obs[keys.AGENTS], obs[keys.AGENT_MASK], obs[keys.AGENT_IS_STATIC],
                                obs[keys.STEP_COUNT])
            window = out[2:] if self.history > 0 else tuple(x.unsqueeze(1) for x in (
                *out, obs[keys.AGENT_MASK], obs[keys.AGENT_IS_STATIC]))
            action = self.policy(*window, obs[keys.PREFERENCE])
            action = action if self._cap is None else self._cap(action, robot, obs[keys.PREFERENCE])
            action = robot_to_world(action, robot) if self._rotate else action
        return self._clip(action, obs[keys.ROBOT_STATE][:, 7]) if self.clip else action

    def _clip(self, action: Tensor, v_pref: Tensor) -> Tensor:
        if self.settings.kinematics == "holonomic":
            return holonomic(action, v_pref, torch.zeros_like(v_pref))[0]
        w = self.settings.max_angular_speed
        return torch.stack([torch.minimum(action[:, 0].clamp_min(0.0), v_pref), action[:, 1].clamp(-w, w)], -1)


def _rebuild(actor_state: Mapping[str, Tensor], config: Any) -> DeployPolicy:
    """A training checkpoint's actor, rebuilt from its config on a one-env training env, as a DeployPolicy."""
    from navidiff.train.loop import make_models, make_train_env

    cfg = OmegaConf.create(config if not isinstance(config, DictConfig) else OmegaConf.to_container(config))
    cfg.algo.num_envs = 1
    with torch.random.fork_rng():  # building draws initial weights: keep the caller's RNG untouched
        actor, _ = make_models(cfg, make_train_env(cfg))
    actor.load_state_dict(actor_state)
    return deploy_policy_of(actor, cfg)
