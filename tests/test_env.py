"""`CrowdNavEnv`: specs, partial resets, seeding, truncation, dtype and device."""
from __future__ import annotations

import dataclasses
import re

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import check_env_specs

from navidiff import keys
from navidiff.envs import CrowdNavEnv
from navidiff.sim.config import EnvConfig, PreferenceConfig, RobotConfig

OBS_KEYS = (
    keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC, keys.PREFERENCE, keys.EVENT, keys.D_MIN,
    keys.STEP_COUNT,
)


def tiny(**fields: object) -> EnvConfig:
    """3 humans + 1 static obstacle on a 2 m circle, 20-step episodes (conf/env/tiny.yaml)."""
    base = dict(
        time_limit=5.0, num_humans=3, num_static=1, circle_radius=2.0, square_width=4.0, goal_change_interval=1.0
    )
    return dataclasses.replace(EnvConfig(), **{**base, **fields})


def to_goal(td: TensorDictBase) -> TensorDictBase:
    """Walk straight to the goal at full speed (holonomic)."""
    rs = td[keys.ROBOT_STATE]
    d = rs[..., 5:7] - rs[..., 0:2]
    td[keys.ACTION] = d / torch.linalg.vector_norm(d, dim=-1, keepdim=True).clamp_min(1e-6)
    return td


@pytest.mark.parametrize("batch", [1, 64])
def test_check_env_specs_default(batch: int) -> None:
    env = CrowdNavEnv(EnvConfig(), batch_size=batch, seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td[keys.ROBOT_STATE].shape == (batch, 9) and td[keys.AGENTS].shape == (batch, 10, 5)
    assert env.action_spec.shape == (batch, 2) and env.reward_spec.shape == (batch, 1)
    td = env.rand_step(td)
    assert env.full_observation_spec.is_in(td["next"].select(*OBS_KEYS))
    assert td["next", keys.REWARD].shape == (batch, 1)
    for key in (keys.DONE, keys.TERMINATED, keys.TRUNCATED):
        assert td["next", key].shape == (batch, 1) and td["next", key].dtype == torch.bool


@pytest.mark.parametrize(
    "fields",
    [
        dict(human_policy="sf"),
        dict(collision_check="pre_step"),
        dict(robot=RobotConfig(kinematics="unicycle", visible=True)),
        dict(scenario="square_crossing", randomize_attributes=True),
    ],
    ids=["sf", "pre_step", "unicycle_visible", "square_random"],
)
def test_check_env_specs_options(fields: dict) -> None:
    check_env_specs(CrowdNavEnv(tiny(**fields), batch_size=4, seed=1))


def test_unicycle_action_spec_bounds() -> None:
    env = CrowdNavEnv(tiny(robot=RobotConfig(kinematics="unicycle", max_angular_speed=2.0)), batch_size=2, seed=0)
    torch.testing.assert_close(env.action_spec.space.low[0], torch.tensor([0.0, -2.0]))
    torch.testing.assert_close(env.action_spec.space.high[0], torch.tensor([1.0, 2.0]))


def test_out_of_range_action_is_norm_clipped() -> None:
    env = CrowdNavEnv(tiny(), batch_size=2, seed=0)
    td = env.reset()
    td[keys.ACTION] = torch.tensor([[5.0, 5.0], [0.3, -0.4]])
    vel = env.step(td)["next", keys.ROBOT_STATE][:, 2:4]
    torch.testing.assert_close(vel, torch.tensor([[2**-0.5, 2**-0.5], [0.3, -0.4]]))


def test_partial_reset_touches_only_masked_envs() -> None:
    env = CrowdNavEnv(tiny(), batch_size=8, seed=0)
    td = env.reset()
    for _ in range(3):
        td = env.step(to_goal(td))["next"].exclude(keys.REWARD)
    before, state = td.clone(), env.sim.state.clone()
    mask = torch.tensor([True, False, False, True, False, False, True, False])
    td[keys.RESET] = mask.unsqueeze(-1)
    out = env.reset(td)
    for key in OBS_KEYS:
        assert torch.equal(out[key][~mask], before[key][~mask]), key
    for name, old in state.tensors().items():
        assert torch.equal(getattr(env.sim.state, name)[~mask], old[~mask]), name
    assert (out[keys.STEP_COUNT] == torch.where(mask, 0, 3)).all()
    assert not torch.equal(out[keys.ROBOT_STATE][mask], before[keys.ROBOT_STATE][mask])
    assert not out[keys.DONE][mask].any()
    assert torch.equal(out[keys.DONE][~mask], before[keys.DONE][~mask])  # kept, even where True


def test_rollout_with_auto_reset_resets_done_envs_only() -> None:
    env = CrowdNavEnv(tiny(), batch_size=16, seed=0)
    roll = env.rollout(45, policy=to_goal, break_when_any_done=False)
    done, count = roll["next", keys.DONE].squeeze(-1), roll["next", keys.STEP_COUNT]
    assert done.any()  # 20-step episodes: everyone ends at least once
    # step counts restart exactly after a done step and never exceed the limit
    assert (roll[keys.STEP_COUNT][:, 1:] == torch.where(done[:, :-1], 0, count[:, :-1])).all()
    assert (count <= 20).all()
    events = roll["next", keys.EVENT]
    assert ((events != keys.EVENT_RUNNING) == done).all()


def test_same_seed_same_rollout_different_seed_different_scene() -> None:
    def roll(seed: int) -> TensorDictBase:
        env = CrowdNavEnv(tiny(), batch_size=4, seed=seed)
        return env.rollout(50, policy=to_goal, break_when_any_done=False)

    a, b = roll(7), roll(7)
    assert (a == b).all()
    c = roll(8)
    assert not torch.equal(a[keys.AGENTS][:, 0], c[keys.AGENTS][:, 0])
    # set_seed on an existing env replays the same scenes
    env = CrowdNavEnv(tiny(), batch_size=4)
    env.set_seed(7)
    assert torch.equal(env.reset()[keys.AGENTS], a[keys.AGENTS][:, 0])


def test_idle_robot_is_truncated_at_step_200() -> None:
    env = CrowdNavEnv(EnvConfig(), batch_size=2, seed=0)
    td = env.reset()
    # move the crowd 100 m away (positions and goals); at <= 1.5 m/s for 50 s it cannot come back
    # (goal re-draws land on the 9 m circle at the origin, 80+ m from the crowd)
    shift = torch.tensor([100.0, 0.0])
    env.sim.state.pos = env.sim.state.pos + shift
    env.sim.state.goal = env.sim.state.goal + shift
    td[keys.ACTION] = torch.zeros(2, 2)
    for k in range(1, 201):
        nxt = env.step(td)["next"]
        if k < 200:
            assert not nxt[keys.DONE].any(), k
    assert nxt[keys.TRUNCATED].all() and not nxt[keys.TERMINATED].any() and nxt[keys.DONE].all()
    assert (nxt[keys.EVENT] == keys.EVENT_TIMEOUT).all() and (nxt[keys.STEP_COUNT] == 200).all()
    assert (nxt[keys.REWARD] == 0).all()  # idle and far from everyone: zero progress, no discomfort


def test_float64_outputs_and_specs() -> None:
    env = CrowdNavEnv(tiny(), batch_size=3, dtype=torch.float64, seed=0)
    check_env_specs(env)
    td = env.rand_step(env.reset())
    for key in (keys.ROBOT_STATE, keys.AGENTS, keys.D_MIN):
        assert td[key].dtype == torch.float64 and td["next", key].dtype == torch.float64
    assert td["next", keys.REWARD].dtype == torch.float64 and env.action_spec.dtype == torch.float64


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_device_propagation() -> None:
    env = CrowdNavEnv(tiny(), batch_size=8, device="cuda", seed=0)
    check_env_specs(env)
    roll = env.rollout(25, policy=to_goal, break_when_any_done=False)
    for key, value in roll.items(True, True):
        assert value.device.type == "cuda", key
    assert env.sim.state.pos.device.type == "cuda"
    # the generator lives on the env device: reseeding the CUDA env replays its scenes
    env.set_seed(0)
    assert torch.equal(env.reset()[keys.AGENTS], roll[keys.AGENTS][:, 0])


def test_bad_arguments_fail_at_construction() -> None:
    with pytest.raises(ValueError, match="batch_size"):
        CrowdNavEnv(tiny(), batch_size=(2, 3))
    with pytest.raises(ValueError, match="env.human_policy"):
        CrowdNavEnv(tiny(human_policy="rvo"), batch_size=2)


def test_reset_output_is_a_fresh_tensordict() -> None:
    env = CrowdNavEnv(tiny(), batch_size=2, seed=0)
    td = env.reset(TensorDict({}, batch_size=[2]))
    assert set(OBS_KEYS) <= set(td.keys()) and not td[keys.DONE].any()
    assert (td[keys.EVENT] == keys.EVENT_RUNNING).all() and (td[keys.STEP_COUNT] == 0).all()
    assert torch.isfinite(td[keys.D_MIN]).all() and (td[keys.D_MIN] > 0).all()


def test_preference_is_fixed_by_default_and_drawn_per_episode_from_ranges() -> None:
    """Degenerate ranges: the configured constants and the same scenes as before; ranges: new draws at resets only."""
    fixed = CrowdNavEnv(tiny(), batch_size=4, seed=3)
    td = fixed.reset()
    assert torch.equal(td[keys.PREFERENCE], torch.tensor([[0.25, 0.0, 1.0]]).expand(4, 3))
    pref = PreferenceConfig(social_distance_range=(0.1, 1.0), sides=(-1, 1), speed_fraction_range=(0.5, 1.0))
    env = CrowdNavEnv(tiny(preference=pref), batch_size=256, seed=3)
    out = env.reset()
    assert torch.equal(out[keys.AGENTS], fixed.__class__(tiny(), batch_size=256, seed=3).reset()[keys.AGENTS])
    p = out[keys.PREFERENCE]
    assert ((p[:, 0] >= 0.1) & (p[:, 0] <= 1.0)).all() and p[:, 0].std() > 0.2
    assert set(p[:, 1].tolist()) == {-1.0, 1.0} and ((p[:, 2] >= 0.5) & (p[:, 2] <= 1.0)).all()
    nxt = env.step(to_goal(out))["next"]
    assert torch.equal(nxt[keys.PREFERENCE], p)  # constant within an episode
    mask = torch.zeros(256, dtype=torch.bool)
    mask[:8] = True
    nxt[keys.RESET] = mask.unsqueeze(-1)
    again = env.reset(nxt)[keys.PREFERENCE]
    assert torch.equal(again[8:], p[8:]) and not torch.equal(again[:8], p[:8])


@pytest.mark.parametrize("field, value, needle", [
    ("social_distance_range", (0.5, 0.2), "env.preference.social_distance_range=(0.5, 0.2)"),
    ("sides", (2,), "env.preference.sides=(2,)"),
    ("speed_fraction_range", (0.5, 1.5), "hi must be <= 1"),
])
def test_bad_preference_ranges_name_the_field(field: str, value: object, needle: str) -> None:
    cfg = tiny(preference=PreferenceConfig(**{field: value}))
    with pytest.raises(ValueError, match=re.escape(needle)):
        cfg.validate()


def test_fixed_robot_goal_replaces_the_scenarios_goal_and_turns_the_heading() -> None:
    from navidiff.envs import make_env, make_env_config

    free = make_env(make_env_config(["env=tiny"]), batch_size=6, transforms=False).reset()
    fixed = make_env(make_env_config(["env=tiny", "env.robot.goal=[-2.0,1.5]"]), batch_size=6, transforms=False).reset()
    r, f = free["robot_state"], fixed["robot_state"]
    torch.testing.assert_close(f[:, :2], r[:, :2])  # the same starts (and crowd): only the goal differs
    torch.testing.assert_close(fixed["agents"], free["agents"])
    torch.testing.assert_close(f[:, 5:7], torch.tensor([[-2.0, 1.5]]).expand(6, 2))
    d = f[:, 5:7] - f[:, :2]
    torch.testing.assert_close(f[:, 8], torch.atan2(d[:, 1], d[:, 0]))
    with pytest.raises(ValueError, match=r"env.robot.goal=.*two finite numbers"):
        make_env(make_env_config(["env=tiny", "env.robot.goal=[1.0,nan]"]), transforms=False)


def _stepped(env: CrowdNavEnv, steps: int) -> list[TensorDictBase]:
    """`steps` auto-resetting steps with the same per-env command (standing still: humans end episodes)."""
    td, out = env.reset(), []
    for _ in range(steps):
        td[keys.ACTION] = torch.zeros(env.batch_size[0], 2)
        stepped, td = env.step_and_maybe_reset(td)
        out.append(stepped.clone())
    return out


def test_episodes_do_not_depend_on_the_number_of_envs() -> None:
    """Envs 0-2 of a 3-env and of a 7-env batch run the same episodes, the resets after their ends
    included: env b's j-th episode depends on (seed, b, j) alone. Preferences are drawn per episode."""
    pref = PreferenceConfig(social_distance_range=(0.1, 1.0), sides=(-1, 0, 1), speed_fraction_range=(0.5, 1.0))
    cfg = tiny(preference=pref, time_limit=2.5)  # 10-step episodes: several resets per env
    small, large = (_stepped(CrowdNavEnv(cfg, batch_size=b, seed=5), 45) for b in (3, 7))
    for a, b in zip(small, large):
        for key in (*OBS_KEYS, keys.REWARD, keys.DONE):
            x = a["next", key] if key in (keys.REWARD, keys.DONE) else a[key]
            y = b["next", key] if key in (keys.REWARD, keys.DONE) else b[key]
            assert torch.equal(x, y[:3]), key
    assert int(sum(s["next", keys.DONE].sum() for s in small)) >= 9  # episodes really ended and reset
    other = _stepped(CrowdNavEnv(cfg, batch_size=3, seed=6), 1)
    assert not torch.equal(other[0][keys.AGENTS], small[0][keys.AGENTS])


def test_rng_state_continues_every_slot_stream() -> None:
    """A restored env (a resumed training) starts each slot's next episode, as the original would."""
    env = CrowdNavEnv(tiny(time_limit=2.5), batch_size=4, seed=2)
    _stepped(env, 23)
    state = env.get_rng_state()
    assert state["episode"].tolist() == (env.episode_index + 1).tolist() and (state["episode"] >= 2).all()
    fresh = CrowdNavEnv(tiny(time_limit=2.5), batch_size=4, seed=2)
    fresh.set_rng_state(state)
    assert torch.equal(fresh.reset()[keys.AGENTS], env.reset()[keys.AGENTS])
    with pytest.raises(ValueError, match=r"env RNG state holds 4 slots, this env has 3"):
        CrowdNavEnv(tiny(), batch_size=3, seed=2).set_rng_state(state)
    with pytest.warns(RuntimeWarning, match="before per-episode scene keys"):
        fresh.set_rng_state({"scene": torch.zeros(5056, dtype=torch.uint8)})


def test_an_env_with_first_slot_runs_those_slots_episodes() -> None:
    whole = CrowdNavEnv(tiny(), batch_size=9, seed=4).reset()
    tail = CrowdNavEnv(tiny(), batch_size=4, seed=4, first_slot=5).reset()
    for key in OBS_KEYS:
        assert torch.equal(tail[key], whole[key][5:]), key
    with pytest.raises(ValueError, match=r"first_slot=-1: expected an integer >= 0"):
        CrowdNavEnv(tiny(), batch_size=2, first_slot=-1)
