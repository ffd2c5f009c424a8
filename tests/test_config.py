"""Hydra tree: every option of every group composes and validates; bad values fail with field + value."""
from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from navidiff.envs import factory
from navidiff.envs.factory import conf_dir, make_env_config, to_env_config
from navidiff.sim.config import EnvConfig, OrcaConfig, RewardConfig, RobotConfig, SocialForceConfig

CONF = Path(__file__).resolve().parents[1] / "conf"
ENV_OPTIONS = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
REWARD_OPTIONS = sorted(p.stem for p in (CONF / "reward").glob("*.yaml"))
SUB = {"orca": OrcaConfig, "sf": SocialForceConfig, "robot": RobotConfig, "reward": RewardConfig}


def _compose(overrides: list[str], hydra: bool = False) -> Any:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=overrides, return_hydra_config=hydra)


def test_groups_are_complete() -> None:
    assert {"navistar", "crowdnav", "square", "tiny"} <= set(ENV_OPTIONS)
    assert {"navistar", "crowdnav"} <= set(REWARD_OPTIONS)


@pytest.mark.parametrize("reward", REWARD_OPTIONS)
@pytest.mark.parametrize("env", ENV_OPTIONS)
def test_every_option_composes_and_validates(env: str, reward: str) -> None:
    cfg = _compose([f"env={env}", f"reward={reward}"])
    node = OmegaConf.to_container(cfg.env, resolve=True)
    # the composed node carries every EnvConfig field, nothing more (from_dict rejects extras)
    assert set(node) == {f.name for f in dataclasses.fields(EnvConfig)}
    for name, cls in SUB.items():
        assert set(node[name]) == {f.name for f in dataclasses.fields(cls)}, name
    env_cfg = EnvConfig.from_dict(node).validate()
    # reward=preference keeps NaviSTAR's env reward and adds the teachers' preference terms at the root
    assert env_cfg.reward.name == ("navistar" if reward == "preference" else reward)
    assert to_env_config(cfg) == env_cfg


def test_every_yaml_line_is_commented() -> None:
    files = sorted(CONF.rglob("*.yaml"))
    assert files
    for path in files:
        for i, line in enumerate(path.read_text().splitlines(), 1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            assert "#" in text, f"{path.relative_to(CONF)}:{i} has no comment: {line!r}"


def test_reward_files_target_env_reward() -> None:
    for path in (CONF / "reward").glob("*.yaml"):
        header = "# @package _global_" if path.stem == "preference" else "# @package env.reward"
        assert path.read_text().splitlines()[0] == header, path
    cfg = _compose(["reward=preference"])
    assert cfg.env.reward == _compose(["reward=navistar"]).env.reward
    assert set(cfg.preference_reward) == {"w_dist", "w_speed", "w_side", "side_radius"}


def test_root_fields_and_hydra_settings() -> None:
    cfg = _compose([], hydra=True)
    assert cfg.seed == 0 and cfg.device == "cpu" and cfg.dtype == "float32"
    assert cfg.batch_size == 1 and cfg.threads == 1 and cfg.history == 6
    assert cfg.hydra.job.chdir is False
    assert cfg.hydra.run.dir.startswith(f"{cfg.output_dir}/")


def test_navistar_defaults_match_design() -> None:
    """design.md section 4, number by number."""
    c = to_env_config(_compose([]))
    assert (c.time_step, c.time_limit, c.max_steps) == (0.25, 50.0, 200)
    assert (c.num_humans, c.num_static) == (10, 0)
    assert (c.human_radius, c.human_v_pref, c.randomize_attributes) == (0.3, 1.0, False)
    assert c.v_pref_range == (0.5, 1.5) and c.radius_range == (0.3, 0.5)
    assert (c.scenario, c.circle_radius, c.square_width) == ("circle_crossing", 9.0, 20.0)
    assert (c.start_noise, c.placement_clearance) == (0.5, 0.25)
    assert (c.goal_change_interval, c.goal_change_prob, c.end_goal_change_prob) == (5.0, 0.5, 1.0)
    assert c.human_policy == "orca" and c.collision_check == "swept"
    o = c.orca
    assert (o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst) == (10.0, -1, 5.0, 5.0)
    assert (o.safety_space, o.radius_inflation) == (0.25, 0.01)
    assert (c.sf.A, c.sf.B, c.sf.KI) == (2.0, 1.0, 1.0)
    r = c.robot
    assert (r.radius, r.v_pref, r.kinematics, r.visible) == (0.3, 1.0, "holonomic", False)
    assert math.isclose(r.max_angular_speed, math.pi)
    w = c.reward
    assert (w.name, w.success_reward, w.collision_penalty) == ("navistar", 10.0, -20.0)
    assert (w.discomfort_dist, w.discomfort_scale, w.progress_scale) == (0.25, 10.0, 2.0)
    assert c == EnvConfig()  # the dataclass defaults are the navistar setting too


def test_crowdnav_values() -> None:
    """vita-epfl/CrowdNav env.config and policy/orca.py."""
    c = to_env_config(_compose(["env=crowdnav", "reward=crowdnav"]))
    assert (c.time_step, c.time_limit, c.num_humans) == (0.25, 25.0, 5)
    assert (c.circle_radius, c.square_width, c.placement_clearance) == (4.0, 10.0, 0.2)
    assert (c.goal_change_prob, c.end_goal_change_prob) == (0.0, 0.0)
    assert (c.orca.safety_space, c.orca.max_neighbors, c.orca.neighbor_dist) == (0.0, 10, 10.0)
    assert c.robot.visible is False
    w = c.reward
    assert (w.success_reward, w.collision_penalty, w.discomfort_dist) == (1.0, -0.25, 0.2)
    assert (w.discomfort_scale, w.progress_scale) == (0.5, 0.0)


def test_square_and_tiny() -> None:
    s = to_env_config(_compose(["env=square"]))
    assert s.scenario == "square_crossing" and s.square_width == 20.0 and s.num_humans == 10
    t = to_env_config(_compose(["env=tiny"]))
    assert (t.num_humans, t.time_limit) == (3, 5.0)


@pytest.mark.parametrize(
    "overrides, fragments",
    [
        (["env.human_policy=rvo"], ["env.human_policy='rvo'", "unknown human policy", "'orca', 'sf'"]),
        (["env.num_humans=-1"], ["env.num_humans=-1", ">= 0"]),
        (["env.num_static=-2"], ["env.num_static=-2"]),
        (["env.num_humans=40", "env.circle_radius=4"],
         ["env.num_humans=40", "env.circle_radius=4", "at most"]),
        (["env=square", "env.num_humans=100", "env.square_width=5"],
         ["env.num_humans=100", "env.square_width=5"]),
        (["+env.foo=1"], ["env: unknown field 'foo'"]),
        (["+env.orca.bar=1"], ["env.orca: unknown field 'bar'"]),
        (["env.scenario=corridor"], ["env.scenario='corridor'", "'circle_crossing', 'square_crossing'"]),
        (["env.robot.kinematics=diff"], ["env.robot.kinematics='diff'", "'holonomic', 'unicycle'"]),
        (["reward=crowdnav", "env.reward.name=foo"], ["env.reward.name='foo'", "'navistar', 'crowdnav'"]),
    ],
)
def test_bad_overrides_raise(overrides: list[str], fragments: list[str]) -> None:
    cfg = _compose(overrides)
    with pytest.raises(ValueError) as err:
        to_env_config(cfg)
    for fragment in fragments:
        assert fragment in str(err.value), (fragment, str(err.value))


def _set(cfg: EnvConfig, path: str, value: Any) -> EnvConfig:
    head, _, tail = path.partition(".")
    if tail:
        return dataclasses.replace(cfg, **{head: dataclasses.replace(getattr(cfg, head), **{tail: value})})
    return dataclasses.replace(cfg, **{head: value})


@pytest.mark.parametrize(
    "path, value",
    [
        ("time_step", 0.0), ("time_step", -0.25), ("time_limit", 0.1), ("num_humans", 2.5),
        ("circle_radius", 0.0), ("square_width", -1.0), ("start_noise", -0.1),
        ("placement_clearance", -0.01), ("max_placement_rounds", 0), ("human_radius", 0.0),
        ("human_v_pref", -1.0), ("v_pref_range", (1.5, 0.5)), ("radius_range", (0.0, 0.5)),
        ("goal_change_interval", 0.0), ("goal_change_prob", 1.5), ("end_goal_change_prob", -0.1),
        ("collision_check", "post"), ("randomize_attributes", "yes"), ("time_step", float("nan")),
        ("orca.neighbor_dist", 0.0), ("orca.max_neighbors", 0), ("orca.max_neighbors", -2),
        ("orca.time_horizon", 0.0), ("orca.safety_space", -0.1), ("sf.B", 0.0), ("sf.KI", -1.0),
        ("robot.radius", 0.0), ("robot.v_pref", 0.0), ("robot.max_angular_speed", 0.0),
        ("robot.visible", 1), ("reward.collision_penalty", 20.0), ("reward.discomfort_dist", -0.2),
    ],
)
def test_bad_values_name_field_and_value(path: str, value: Any) -> None:
    with pytest.raises(ValueError) as err:
        _set(EnvConfig(), path, value).validate()
    assert f"env.{path}={value!r}" in str(err.value)


def test_all_violations_reported_together() -> None:
    cfg = dataclasses.replace(EnvConfig(), time_step=0.0, num_humans=-3, human_policy="x")
    with pytest.raises(ValueError) as err:
        cfg.validate()
    msg = str(err.value)
    assert "env.time_step=0.0" in msg and "env.num_humans=-3" in msg and "env.human_policy='x'" in msg


def test_feasibility_bounds() -> None:
    # 2 pi 4 / 0.85 = 29.6: 29 humans fit on the 4 m circle, 30 do not
    ok = dataclasses.replace(EnvConfig(), circle_radius=4.0, num_humans=29)
    ok.validate()
    with pytest.raises(ValueError, match=r"env.num_humans=30 with env.circle_radius=4.0.*at most 29"):
        dataclasses.replace(ok, num_humans=30).validate()
    # larger humans need more room
    with pytest.raises(ValueError, match="env.num_humans=29"):
        dataclasses.replace(ok, randomize_attributes=True).validate()
    with pytest.raises(ValueError, match="env.num_static=10 with env.circle_radius=1.0"):
        dataclasses.replace(EnvConfig(), circle_radius=1.0, num_static=10, num_humans=1).validate()
    EnvConfig(num_humans=0, num_static=0).validate()


def test_make_env_config_and_missing_conf(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = make_env_config(["env=tiny", "seed=7"])
    assert cfg.env.num_humans == 3 and cfg.seed == 7
    assert conf_dir() == CONF
    monkeypatch.setattr(factory, "__file__", "/nonexistent/src/navidiff/envs/factory.py")
    with pytest.raises(FileNotFoundError, match=re.escape("/nonexistent/conf/config.yaml")):
        make_env_config([])


def test_make_env_from_every_config_form() -> None:
    from navidiff.envs.crowdnav import CrowdNavEnv
    from navidiff.envs.factory import make_env

    root = make_env_config(["env=tiny", "batch_size=3", "history=2", "dtype=float64"])
    env = make_env(root)
    assert env.batch_size == (3,) and env.base_env.float_dtype == factory.DTYPES["float64"]
    assert env.observation_spec["hist", "robot_rc"].shape == (3, 2, 9)
    assert env.observation_spec["robot_rc"].dtype == factory.DTYPES["float64"]
    bare = make_env(root.env, batch_size=2, transforms=False)
    assert isinstance(bare, CrowdNavEnv) and bare.batch_size == (2,)
    assert make_env(to_env_config(root), seed=1).batch_size == (1,)
    with pytest.raises(ValueError, match="dtype='float16'"):
        make_env(root, dtype="float16")
    with pytest.raises(ValueError, match="history=-1"):
        make_env(root, history=-1)
