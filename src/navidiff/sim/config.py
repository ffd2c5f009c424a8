"""Plain configuration of the crowd simulator (no Hydra, no torchrl).

`EnvConfig` mirrors `conf/env/*.yaml` field for field; `EnvConfig.from_dict` builds it from the
composed Hydra node and `validate` rejects bad values at start-up with the field name, the value and
what is allowed.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

HUMAN_POLICIES = ("orca", "sf", "replay")
ORCA_BACKENDS = ("torch", "numba", "auto")  # navidiff.sim.orca.resolve_backend
SCENARIOS = ("circle_crossing", "square_crossing")
KINEMATICS = ("holonomic", "unicycle")
COLLISION_CHECKS = ("swept", "pre_step")
REWARDS = ("navistar", "crowdnav")
REPLAY_SCENES = ("eth", "hotel", "univ", "zara1", "zara2")  # envs/replay/<scene>.yaml


@dataclass
class OrcaConfig:
    neighbor_dist: float = 10.0  # m, neighbours strictly closer than this are considered
    max_neighbors: int = -1  # -1: all agents (CrowdNav/RVO2 use 10)
    time_horizon: float = 5.0  # s, horizon of the velocity obstacles between agents
    time_horizon_obst: float = 5.0  # s, kept for RVO2 parity (no polygon obstacles here)
    safety_space: float = 0.25  # m, added to the radius given to ORCA
    radius_inflation: float = 0.01  # m, CrowdNav adds 0.01 to every ORCA radius
    backend: str = "auto"  # torch (reference) | numba (fused CPU kernel) | auto (numba on CPU, torch on GPU)


@dataclass
class SocialForceConfig:
    A: float = 2.0  # interaction strength (DSRNN)
    B: float = 1.0  # interaction range, m
    KI: float = 1.0  # relaxation gain towards the preferred velocity


@dataclass
class RobotConfig:
    radius: float = 0.3
    v_pref: float = 1.0
    kinematics: str = "holonomic"  # holonomic: (vx, vy) norm-clipped to v_pref; unicycle: (v, omega)
    max_angular_speed: float = math.pi  # rad/s, unicycle only
    visible: bool = False  # humans react to the robot when True
    goal: tuple[float, float] | None = None  # m, world frame: a fixed robot goal for every episode (None: the scenario's)


@dataclass
class RewardConfig:
    name: str = "navistar"
    success_reward: float = 10.0
    collision_penalty: float = -20.0
    discomfort_dist: float = 0.25  # m
    discomfort_scale: float = 10.0  # penalty (d_min - discomfort_dist) * scale * dt
    progress_scale: float = 2.0  # reward scale * (previous distance to goal - distance to goal)


@dataclass
class ReplayConfig:
    """Recorded-crowd replay (``human_policy="replay"``; docs/replay.md)."""

    scene: str = "zara1"  # one of REPLAY_SCENES: envs/replay/<scene>.yaml
    data_dir: str = "../shared/data/ethucy"  # ETH/UCY folder; relative paths resolve against the repo root


@dataclass
class PreferenceConfig:
    """Per-episode human preferences of the condition I_C (observation ``keys.PREFERENCE``).

    Each episode draws ``social_distance`` ~ U(range), ``passing_side`` uniformly from ``sides``
    (-1 left, 0 no preference, +1 right) and ``speed_fraction`` ~ U(range) (fraction of v_pref).
    Degenerate ranges and a single side draw nothing (the env's random stream is then untouched).
    """

    social_distance_range: tuple[float, float] = (0.25, 0.25)  # m, preferred robot-human gap
    sides: tuple[int, ...] = (0,)  # passing side choices: -1 left, 0 none, +1 right
    speed_fraction_range: tuple[float, float] = (1.0, 1.0)  # fraction of v_pref the person wants

    @property
    def random(self) -> bool:
        """True when any field is drawn per episode."""
        return (self.social_distance_range[0] != self.social_distance_range[1] or len(set(self.sides)) > 1
                or self.speed_fraction_range[0] != self.speed_fraction_range[1])


@dataclass
class EnvConfig:
    time_step: float = 0.25  # s, zero-order hold of the action
    time_limit: float = 50.0  # s, truncation
    num_humans: int = 10
    num_static: int = 0  # static obstacles: motionless humans
    scenario: str = "circle_crossing"
    circle_radius: float = 9.0  # m
    square_width: float = 20.0  # m
    start_noise: float = 0.5  # m, start = R (cos a, sin a) + U(-noise, noise)^2
    placement_clearance: float = 0.25  # m, rejection if closer than r_i + r_j + clearance
    max_placement_rounds: int = 200  # bounded rejection sampling
    human_radius: float = 0.3
    human_v_pref: float = 1.0
    randomize_attributes: bool = False
    v_pref_range: tuple[float, float] = (0.5, 1.5)
    radius_range: tuple[float, float] = (0.3, 0.5)
    human_policy: str = "orca"
    goal_change_interval: float = 5.0  # s; every interval each human re-draws its goal w.p. below
    goal_change_prob: float = 0.5
    end_goal_change_prob: float = 1.0  # re-draw on arrival
    collision_check: str = "swept"
    orca: OrcaConfig = field(default_factory=OrcaConfig)
    sf: SocialForceConfig = field(default_factory=SocialForceConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)  # used by human_policy="replay" only
    preference: PreferenceConfig = field(default_factory=PreferenceConfig)  # I_C preferences per episode

    @property
    def max_steps(self) -> int:
        return int(round(self.time_limit / self.time_step))

    @property
    def num_agents(self) -> int:
        """Humans plus static obstacles (the robot is not counted)."""
        return self.num_humans + self.num_static

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "EnvConfig":
        """Build from a (Hydra/OmegaConf or plain) mapping; unknown fields raise."""
        return _build(cls, dict(d), prefix="env")

    def validate(self) -> "EnvConfig":
        from navidiff.sim.validate import validate_env_config

        validate_env_config(self)
        return self


def _build(cls: type, d: dict, prefix: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in d.items():
        if key.startswith("_"):  # _target_ and friends
            continue
        if key not in fields:
            raise ValueError(f"{prefix}: unknown field {key!r}; allowed fields: {sorted(fields)}")
        sub = {"orca": OrcaConfig, "sf": SocialForceConfig, "robot": RobotConfig, "reward": RewardConfig,
               "replay": ReplayConfig, "preference": PreferenceConfig}
        if key in sub and cls is EnvConfig:
            value = _build(sub[key], dict(value), prefix=f"{prefix}.{key}")
        elif key.endswith("_range") and isinstance(value, (list, tuple)):
            value = tuple(float(v) for v in value)
        elif key in ("sides", "goal") and isinstance(value, (list, tuple)):
            value = tuple(value)
        kwargs[key] = value
    return cls(**kwargs)
