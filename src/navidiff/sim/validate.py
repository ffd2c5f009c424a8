"""Start-up validation of `EnvConfig`: every bad value fails with its field path, value and rule.

`validate_env_config` collects every violation and raises one `ValueError` whose lines read
``env.<field>=<value>: <what is allowed>``, e.g.
``env.human_policy='rvo': unknown human policy; allowed: 'orca', 'sf'``.

Crowd feasibility (see docs/configuration.md, "Feasibility checks"):

* circle crossing: each human start lies on the circle of radius ``R`` and needs an arc of at least
  ``d = 2 * r_max + placement_clearance`` to itself, so ``num_humans * d <= 2 * pi * R``. This is
  half the noise-free requirement (goals are the antipodes of the starts and need room too), the
  slack covering the start noise that lets points leave the circle: it only rejects hopeless
  layouts, and the bounded rejection sampler remains the final judge.
* square crossing, and static obstacles (placed in ``[-(R-1), R-1]^2``): disks of diameter ``d``
  around points of a square of side ``L`` cannot beat the hexagonal packing density
  ``pi / sqrt(12)`` (Thue), so ``n <= (2 / sqrt(3)) * ((L + d) / d) ** 2``; a necessary condition.
"""
from __future__ import annotations

import math
from numbers import Real
from typing import Any

from navidiff.sim.config import (
    COLLISION_CHECKS,
    HUMAN_POLICIES,
    KINEMATICS,
    ORCA_BACKENDS,
    REPLAY_SCENES,
    REWARDS,
    SCENARIOS,
    EnvConfig,
)


def _allowed(choices: tuple[str, ...]) -> str:
    return ", ".join(repr(c) for c in choices)


class _Checker:
    """Accumulates `env.<path>=<value>: <rule>` messages."""

    def __init__(self) -> None:
        self.errors: list[str] = []

    def fail(self, path: str, value: Any, rule: str) -> None:
        self.errors.append(f"env.{path}={value!r}: {rule}")

    def choice(self, path: str, value: Any, choices: tuple[str, ...], what: str) -> None:
        if value not in choices:
            self.fail(path, value, f"unknown {what}; allowed: {_allowed(choices)}")

    def boolean(self, path: str, value: Any) -> bool:
        if not isinstance(value, bool):
            self.fail(path, value, "must be a boolean (true or false)")
            return False
        return True

    def integer(self, path: str, value: Any, lo: int) -> bool:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, value, f"must be an integer >= {lo}")
            return False
        if value < lo:
            self.fail(path, value, f"must be an integer >= {lo}")
            return False
        return True

    def number(self, path: str, value: Any, lo: float | None = None, hi: float | None = None,
               strict: bool = False) -> bool:
        """Checks a finite real in [lo, hi] (or (lo, hi] when strict); returns True if valid."""
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
            self.fail(path, value, "must be a finite number")
            return False
        if lo is not None and (value <= lo if strict else value < lo):
            rule = f"> {lo}" if strict else f">= {lo}"
            if hi is not None:
                rule = f"in ({lo}, {hi}]" if strict else f"in [{lo}, {hi}]"
            self.fail(path, value, f"must be {rule}")
            return False
        if hi is not None and value > hi:
            self.fail(path, value, f"must be in [{lo}, {hi}]" if lo is not None else f"must be <= {hi}")
            return False
        return True

    def positive(self, path: str, value: Any) -> bool:
        return self.number(path, value, 0.0, strict=True)

    def nonneg(self, path: str, value: Any) -> bool:
        return self.number(path, value, 0.0)

    def prob(self, path: str, value: Any) -> bool:
        return self.number(path, value, 0.0, 1.0)

    def positive_range(self, path: str, value: Any) -> bool:
        rule = "must be a pair [lo, hi] of finite numbers with 0 < lo <= hi"
        ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(
            not isinstance(v, bool) and isinstance(v, Real) and math.isfinite(v) for v in value
        )
        if not ok or not 0.0 < value[0] <= value[1]:
            self.fail(path, value, rule)
            return False
        return True


def _hex_capacity(side: float, d: float) -> int:
    """Upper bound on points pairwise >= d apart in a square of side `side` (Thue's density)."""
    return int(math.floor(2.0 / math.sqrt(3.0) * ((side + d) / d) ** 2))


def _check_feasibility(cfg: EnvConfig, c: _Checker) -> None:
    """Conservative necessary conditions for placing the crowd (module docstring)."""
    r_max = cfg.radius_range[1] if cfg.randomize_attributes else cfg.human_radius
    d = 2.0 * r_max + cfg.placement_clearance
    n = cfg.num_humans
    if cfg.scenario == "circle_crossing" and n > 0:
        circumference = 2.0 * math.pi * cfg.circle_radius
        fits = int(math.floor(circumference / d))
        if n > fits:
            c.errors.append(
                f"env.num_humans={n} with env.circle_radius={cfg.circle_radius}: circle too small; "
                f"each human needs an arc of 2 x {r_max} + {cfg.placement_clearance} = {d:.3g} m, "
                f"{n} x {d:.3g} = {n * d:.3g} m > circumference {circumference:.3g} m; at most {fits} "
                f"humans fit, or use env.circle_radius >= {n * d / (2.0 * math.pi):.3g}"
            )
    if cfg.scenario == "square_crossing" and n > 0:
        fits = _hex_capacity(cfg.square_width, d)
        if n > fits:
            side = d * (math.sqrt(n * math.sqrt(3.0) / 2.0) - 1.0)
            c.errors.append(
                f"env.num_humans={n} with env.square_width={cfg.square_width}: square too small; "
                f"humans {d:.3g} m apart (2 x {r_max} + {cfg.placement_clearance}) cannot exceed "
                f"hexagonal packing, at most {fits} fit, or use env.square_width >= {side:.3g}"
            )
    if cfg.num_static > 0:
        side = 2.0 * (cfg.circle_radius - 1.0)
        if side <= 0.0:
            c.errors.append(
                f"env.num_static={cfg.num_static} with env.circle_radius={cfg.circle_radius}: static "
                f"obstacles are placed in [-(R-1), R-1]^2, which needs env.circle_radius > 1"
            )
            return
        fits = _hex_capacity(side, d)
        if cfg.num_static > fits:
            c.errors.append(
                f"env.num_static={cfg.num_static} with env.circle_radius={cfg.circle_radius}: "
                f"obstacles {d:.3g} m apart in the {side:.3g} m square [-(R-1), R-1]^2 cannot exceed "
                f"hexagonal packing; at most {fits} fit"
            )


def _check_replay(cfg: EnvConfig, c: _Checker) -> None:
    """``env.replay.*`` values, and what a recorded crowd cannot do (docs/replay.md).

    Whether the data folder and files exist is checked when the tracks are loaded (env start-up).
    """
    c.choice("replay.scene", cfg.replay.scene, REPLAY_SCENES, "replay scene")
    if not isinstance(cfg.replay.data_dir, str) or not cfg.replay.data_dir:
        c.fail("replay.data_dir", cfg.replay.data_dir, "must be a non-empty path")
    if cfg.human_policy != "replay":
        return
    if cfg.num_static != 0:
        c.fail("num_static", cfg.num_static, "must be 0 with env.human_policy='replay' (no obstacle layout)")
    if cfg.randomize_attributes is True:
        c.fail("randomize_attributes", True,
               "must be false with env.human_policy='replay' (replayed humans have env.human_radius)")
    if cfg.robot.visible is True:
        c.fail("robot.visible", True, "must be false with env.human_policy='replay' (recorded humans cannot react)")


def _check_preference(cfg: EnvConfig, c: _Checker) -> None:
    """``env.preference.*``: ranges of the per-episode I_C preferences."""
    pr = cfg.preference
    sd = pr.social_distance_range
    if not (isinstance(sd, (tuple, list)) and len(sd) == 2 and all(
            not isinstance(v, bool) and isinstance(v, Real) and math.isfinite(v) for v in sd) and 0.0 <= sd[0] <= sd[1]):
        c.fail("preference.social_distance_range", sd, "must be a pair [lo, hi] of finite numbers with 0 <= lo <= hi")
    c.positive_range("preference.speed_fraction_range", pr.speed_fraction_range)
    if (isinstance(pr.speed_fraction_range, (tuple, list)) and len(pr.speed_fraction_range) == 2
            and isinstance(pr.speed_fraction_range[1], Real) and pr.speed_fraction_range[1] > 1.0):
        c.fail("preference.speed_fraction_range", pr.speed_fraction_range, "hi must be <= 1 (a fraction of v_pref)")
    sides = pr.sides
    if not (isinstance(sides, (tuple, list)) and len(sides) >= 1
            and all(not isinstance(v, bool) and v in (-1, 0, 1) for v in sides)):
        c.fail("preference.sides", sides, "must be a non-empty list drawn from -1 (left), 0 (none), 1 (right)")


def validate_env_config(cfg: EnvConfig) -> None:
    """Checks every field of `cfg`; raises one ValueError listing all violations.

    Args:
        cfg: the environment configuration (nested orca / sf / robot / reward included).

    Raises:
        ValueError: ``env.<field>=<value>: <what is allowed>``, one line per violation.
    """
    c = _Checker()
    c.choice("human_policy", cfg.human_policy, HUMAN_POLICIES, "human policy")
    c.choice("scenario", cfg.scenario, SCENARIOS, "scenario")
    c.choice("collision_check", cfg.collision_check, COLLISION_CHECKS, "collision check")
    c.choice("robot.kinematics", cfg.robot.kinematics, KINEMATICS, "robot kinematics")
    c.choice("reward.name", cfg.reward.name, REWARDS, "reward")

    ok_dt = c.positive("time_step", cfg.time_step)
    if c.positive("time_limit", cfg.time_limit) and ok_dt and cfg.time_limit < cfg.time_step:
        c.fail("time_limit", cfg.time_limit, f"must be >= env.time_step={cfg.time_step}")
    ok_counts = c.integer("num_humans", cfg.num_humans, 0)
    ok_counts &= c.integer("num_static", cfg.num_static, 0)
    ok_geom = c.positive("circle_radius", cfg.circle_radius)
    ok_geom &= c.positive("square_width", cfg.square_width)
    c.nonneg("start_noise", cfg.start_noise)
    ok_geom &= c.nonneg("placement_clearance", cfg.placement_clearance)
    c.integer("max_placement_rounds", cfg.max_placement_rounds, 1)
    ok_geom &= c.positive("human_radius", cfg.human_radius)
    c.positive("human_v_pref", cfg.human_v_pref)
    ok_geom &= c.boolean("randomize_attributes", cfg.randomize_attributes)
    c.positive_range("v_pref_range", cfg.v_pref_range)
    ok_geom &= c.positive_range("radius_range", cfg.radius_range)
    c.positive("goal_change_interval", cfg.goal_change_interval)
    c.prob("goal_change_prob", cfg.goal_change_prob)
    c.prob("end_goal_change_prob", cfg.end_goal_change_prob)

    o = cfg.orca
    c.positive("orca.neighbor_dist", o.neighbor_dist)
    if isinstance(o.max_neighbors, bool) or not isinstance(o.max_neighbors, int) or (
        o.max_neighbors != -1 and o.max_neighbors < 1
    ):
        c.fail("orca.max_neighbors", o.max_neighbors, "must be -1 (all agents) or an integer >= 1")
    c.positive("orca.time_horizon", o.time_horizon)
    c.positive("orca.time_horizon_obst", o.time_horizon_obst)
    c.nonneg("orca.safety_space", o.safety_space)
    c.nonneg("orca.radius_inflation", o.radius_inflation)
    c.choice("orca.backend", o.backend, ORCA_BACKENDS, "ORCA backend")

    c.nonneg("sf.A", cfg.sf.A)
    c.positive("sf.B", cfg.sf.B)
    c.positive("sf.KI", cfg.sf.KI)

    r = cfg.robot
    c.positive("robot.radius", r.radius)
    c.positive("robot.v_pref", r.v_pref)
    c.positive("robot.max_angular_speed", r.max_angular_speed)
    c.boolean("robot.visible", r.visible)
    if r.goal is not None:
        g = r.goal
        if (not isinstance(g, (tuple, list)) or len(g) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in g)):
            c.fail("robot.goal", g, "must be null or two finite numbers [x, y] (m, world frame)")

    w = cfg.reward
    c.number("reward.success_reward", w.success_reward)
    c.number("reward.collision_penalty", w.collision_penalty, hi=0.0)
    c.nonneg("reward.discomfort_dist", w.discomfort_dist)
    c.nonneg("reward.discomfort_scale", w.discomfort_scale)
    c.nonneg("reward.progress_scale", w.progress_scale)

    _check_preference(cfg, c)
    _check_replay(cfg, c)
    # replayed crowds come from the recording, not from the circle / square sampler
    if ok_counts and ok_geom and not c.errors and cfg.human_policy != "replay":
        _check_feasibility(cfg, c)
    if c.errors:
        raise ValueError("\n".join(c.errors) if len(c.errors) == 1 else
                         "invalid env config:\n  " + "\n  ".join(c.errors))


def check_preference(values: Any, name: str = "preferences") -> tuple[float, float, float]:
    """``(social_distance m in [0, 3], passing_side -1 / 0 / +1, speed_fraction in (0, 1])`` as floats, else a
    ValueError naming ``name``, the value and what is allowed (the Planner's ``preferences``,
    ``eval.test_preference``, a Table P grid point)."""
    try:
        if isinstance(values, (str, bytes, dict)):  # "0.2,0,1" would iterate its characters
            raise TypeError
        items = [float(x) for x in values]
    except (TypeError, ValueError):
        raise ValueError(f"{name}={values!r}: expected [social_distance, passing_side, speed_fraction]") from None
    if len(items) != 3:
        raise ValueError(f"{name}: {list(values)!r} has {len(items)} values; expected 3: (social_distance m, "
                         "passing_side -1/0/+1, speed_fraction)")
    d, side, f = items
    if not all(math.isfinite(x) for x in items):
        raise ValueError(f"{name}: {items!r} has a non-finite value; every entry must be a finite number")
    if not 0.0 <= d <= 3.0:
        raise ValueError(f"{name}: social_distance {d:g} m is outside [0, 3] m")
    if side not in (-1.0, 0.0, 1.0):
        raise ValueError(f"{name}: passing_side {side:g} must be -1 (left), 0 (none) or 1 (right)")
    if not 0.0 < f <= 1.0:
        raise ValueError(f"{name}: speed_fraction {f:g} must be in (0, 1] (a fraction of v_pref)")
    return d, side, f
