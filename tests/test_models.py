"""Actor / critic from conf/model on env=tiny: keys, shapes, action box, log-probs, interaction types, PPO."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ClipPPOLoss

from navidiff import keys
from navidiff.envs import make_env, make_env_config
from navidiff.models import make_actor, make_critic, make_encoder, observation_sizes
from navidiff.models.heads import BoxTanhNormal

CONF = Path(__file__).resolve().parents[1] / "conf" / "model"
OPTIONS = {g: sorted(p.stem for p in (CONF / g).glob("*.yaml")) for g in ("encoder", "actor", "critic")}


def _cfg(*overrides: str, encoder: str = "mlp", actor: str = "gaussian", critic: str = "value") -> DictConfig:
    """Root config on env=tiny with the given model groups (conf/config.yaml lists all three)."""
    groups = [f"model/encoder={encoder}", f"model/actor={actor}", f"model/critic={critic}"]
    return make_env_config(["env=tiny", "batch_size=4", *overrides, *groups])


def _setup(*overrides: str, encoder: str = "mlp") -> tuple:
    cfg = _cfg(*overrides, encoder=encoder)
    env = make_env(cfg)
    torch.manual_seed(0)
    return cfg, env, make_actor(cfg.model, env), make_critic(cfg.model, env)


def _box(env: object) -> tuple[torch.Tensor, torch.Tensor]:
    space = env.action_spec.space
    return space.low[0], space.high[0]


def test_groups_are_complete() -> None:
    assert {"star", "mlp"} <= set(OPTIONS["encoder"])
    assert OPTIONS["actor"] == ["diffusion", "gaussian"] and "value" in OPTIONS["critic"]


@pytest.mark.parametrize("history", [6, 0])
@pytest.mark.parametrize("encoder", OPTIONS["encoder"])
def test_every_option_builds_actor_and_critic(encoder: str, history: int) -> None:
    for actor_name in OPTIONS["actor"]:
        for critic_name in OPTIONS["critic"]:
            cfg = _cfg(f"history={history}", encoder=encoder, actor=actor_name, critic=critic_name)
            env = make_env(cfg)
            actor, critic = make_actor(cfg.model, env), make_critic(cfg.model, env)
            td = env.reset()
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                actor(td)
                critic(td)
            b, n, d = 4, env.observation_spec[keys.AGENTS_RC].shape[-2], cfg.model.encoder.d_model
            assert td[keys.ROBOT_FEAT].shape == (b, d) and keys.AGENT_FEAT not in td.keys()  # no PH stage
            loc = keys.LOC if actor_name == "gaussian" else keys.CAND_ACTIONS
            k = () if actor_name == "gaussian" else (cfg.model.actor.candidates,)
            assert td[loc].shape == (b, *k, 2) and td[keys.SCALE].shape == (b, 2) and (td[keys.SCALE] > 0).all()
            assert td[keys.ACTION].shape == (b, 2) and td[actor.log_prob_keys[0]].shape == (b,)
            assert td[keys.STATE_VALUE].shape == (b, 1)
            assert actor.log_prob_keys[0] == keys.ACTION_LOG_PROB
            assert keys.STATE_VALUE in critic.out_keys
            assert not {id(p) for p in actor.parameters()} & {id(p) for p in critic.parameters()}
            # spec conformance: what the actor writes lies in the env's action spec
            assert env.action_spec.is_in(td[keys.ACTION])


def test_observation_sizes_and_make_encoder() -> None:
    cfg = _cfg(encoder="star")
    sizes = observation_sizes(make_env(cfg))
    assert sizes == {"n_agents": 4, "robot_dim": 9, "agent_dim": 7, "history": 6}
    enc = make_encoder(cfg.model.encoder, **sizes)
    assert enc.d_model == cfg.model.encoder.d_model and enc.history == 6
    assert observation_sizes(make_env(cfg, history=0))["history"] == 0


def test_log_prob_is_the_distribution_log_prob_of_the_action() -> None:
    _, env, actor, _ = _setup(encoder="star")
    td = env.reset()
    with set_exploration_type(ExplorationType.RANDOM):
        actor(td)
    dist = actor.get_dist(td)
    assert isinstance(dist, BoxTanhNormal)
    lp = td[keys.ACTION_LOG_PROB]
    assert torch.isfinite(lp).all()
    torch.testing.assert_close(dist.log_prob(td[keys.ACTION]), lp, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(actor.log_prob(td), lp, atol=1e-4, rtol=1e-4)


def test_actions_stay_in_the_box_even_for_extreme_parameters() -> None:
    _, env, actor, _ = _setup()
    low, high = _box(env)
    last = actor.module[0][1].module.mlp[-1]  # the head's output layer
    with torch.no_grad():
        last.bias.copy_(torch.tensor([50.0, -50.0, 5.0, 5.0]))  # loc far out, large scale
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        for _ in range(5):
            a = actor(td)[keys.ACTION]
            assert ((a >= low) & (a <= high)).all()
            assert torch.isfinite(td[keys.ACTION_LOG_PROB]).all()
    assert (td[keys.LOC].abs() <= 3.0 + 1e-6).all()  # loc_bound


def test_unicycle_box_is_respected() -> None:
    _, env, actor, _ = _setup("env.robot.kinematics=unicycle")
    low, high = _box(env)
    assert low[0] == 0.0  # v in [0, v_pref]: an asymmetric box
    td = env.reset()
    with torch.no_grad():
        with set_exploration_type(ExplorationType.RANDOM):
            a = actor(td)[keys.ACTION]
        assert ((a >= low) & (a <= high)).all()
        m = actor(td)[keys.ACTION]
    torch.testing.assert_close(m, low + (high - low) * (torch.tanh(td[keys.LOC]) + 1) / 2)


def test_deterministic_mode_and_random_interaction() -> None:
    _, env, actor, _ = _setup()
    low, high = _box(env)
    td = env.reset()
    with torch.no_grad():
        default = actor(td.clone())[keys.ACTION]  # default_interaction_type: deterministic
        with set_exploration_type(ExplorationType.MODE):
            mode = actor(td.clone())
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            det = actor(td.clone())[keys.ACTION]
        with set_exploration_type(ExplorationType.RANDOM):
            r1, r2 = actor(td.clone())[keys.ACTION], actor(td.clone())[keys.ACTION]
    expected = low + (high - low) * (torch.tanh(mode[keys.LOC]) + 1) / 2
    torch.testing.assert_close(mode[keys.ACTION], expected)
    assert torch.equal(default, det) and torch.equal(det, mode[keys.ACTION])
    assert not torch.equal(r1, r2) and not torch.equal(r1, det)


def test_random_default_interaction_type_from_config() -> None:
    cfg = _cfg()
    node = OmegaConf.merge(cfg.model, {"actor": {"default_interaction_type": "random"}})
    env = make_env(cfg)
    actor = make_actor(node, env)
    td = env.reset()
    with torch.no_grad():
        assert not torch.equal(actor(td.clone())[keys.ACTION], actor(td.clone())[keys.ACTION])


def test_state_independent_scale() -> None:
    cfg = _cfg()
    node = OmegaConf.merge(cfg.model, {"actor": {"state_dependent_scale": False, "init_scale": 0.5}})
    env = make_env(cfg)
    td = env.reset()
    make_actor(node, env)(td)
    torch.testing.assert_close(td[keys.SCALE], torch.full((4, 2), 0.5))


def test_critic_on_two_batch_dims() -> None:
    _, env, _, critic = _setup(encoder="star")
    td = env.reset()
    flat = critic(td.clone())[keys.STATE_VALUE]
    two = critic(td.reshape(2, 2))[keys.STATE_VALUE]
    assert two.shape == (2, 2, 1)
    torch.testing.assert_close(two.reshape(4, 1), flat, atol=1e-6, rtol=1e-6)


def _ppo_batch(env: object, actor: object, critic: object) -> TensorDictBase:
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(3, actor, break_when_any_done=False)
        critic(data)
    g = torch.Generator().manual_seed(0)
    data["advantage"] = torch.randn(*data.batch_size, 1, generator=g)
    data["value_target"] = torch.randn(*data.batch_size, 1, generator=g)
    return data.reshape(-1)


@pytest.mark.parametrize("encoder", OPTIONS["encoder"])
def test_clip_ppo_loss_first_ratio_is_one_and_grads_reach_everything(encoder: str) -> None:
    _, env, actor, critic = _setup(encoder=encoder)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, critic_coeff=0.5,
                       loss_critic_type="l2", normalize_advantage=True, clip_value=0.2)
    assert loss.tensor_keys.sample_log_prob == actor.log_prob_keys[0]
    out = loss(_ppo_batch(env, actor, critic))
    assert abs(out["kl_approx"].item()) < 1e-5 and out["clip_fraction"].item() == 0.0
    assert abs(out["max_ratio"].item() - 1.0) < 1e-4
    (out["loss_objective"] + out["loss_critic"]).backward()
    for name, p in [*actor.named_parameters(), *critic.named_parameters()]:
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert sum(p.grad.abs().sum() for p in actor.parameters()) > 0


def test_unknown_config_field_fails_with_the_field() -> None:
    cfg = _cfg()
    env = make_env(cfg)
    bad = OmegaConf.merge(OmegaConf.to_container(cfg.model), {"encoder": {"width": 3}})
    with pytest.raises(ValueError, match="width"):
        make_actor(bad, env)
    bad = OmegaConf.merge(cfg.model, {"actor": {"activation": "gelu"}})
    with pytest.raises(ValueError, match="activation='gelu'"):
        make_actor(bad, env)
    bad = OmegaConf.merge(_cfg(encoder="star").model, {"encoder": {"heads": 3}})
    with pytest.raises(ValueError, match="heads=3"):
        make_critic(bad, env)


def test_models_follow_the_env_dtype() -> None:
    _, env, actor, critic = _setup("dtype=float64")
    with set_exploration_type(ExplorationType.RANDOM):
        td = critic(actor(env.reset()))
    assert td[keys.ACTION].dtype == td[keys.ACTION_LOG_PROB].dtype == td[keys.STATE_VALUE].dtype == torch.float64


def test_scale_map_bounds_the_scale_and_starts_at_init_scale() -> None:
    from navidiff.models.heads import ScaleMap

    raw = torch.linspace(-40.0, 40.0, 801, dtype=torch.float64, requires_grad=True)
    bounded, free = ScaleMap(1.0, 0.01, 1.5), ScaleMap(1.0, 0.01, None)
    s = bounded(raw)
    assert float(bounded(torch.zeros(1, dtype=torch.float64))) == pytest.approx(1.0, abs=1e-12)
    assert float(free(torch.zeros(1, dtype=torch.float64))) == pytest.approx(1.0, abs=1e-12)
    assert float(s.min()) >= 0.01 and float(s.max()) <= 1.5
    assert float(s.max()) == pytest.approx(1.5, abs=1e-12) and float(s.min()) == pytest.approx(0.01, abs=1e-12)
    assert bool((s.diff() >= 0).all())  # monotone in raw
    assert float(free(raw).max()) == pytest.approx(40.0 + free.bias + 0.01, rel=1e-12)  # softplus: grows without bound
    # the sigmoid bound has gradient 1/4 (max - min) at b, so raw = 0 is not a flat spot
    x = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(bounded(x).sum(), [x])
    u = (1.0 - 0.01) / 1.49
    assert float(g) == pytest.approx(1.49 * u * (1 - u), rel=1e-9)
    for bad in (1.0, 0.5):
        with pytest.raises(ValueError, match="max_scale"):
            ScaleMap(1.0, 0.01, bad)


def test_gaussian_actor_scale_respects_max_scale_from_config() -> None:
    cfg = make_env_config(["env=tiny", "model/encoder=mlp", "model.actor.max_scale=1.2"])
    env = make_env(cfg)
    actor = make_actor(cfg.model, env)
    head = next(m for m in actor.modules() if hasattr(m, "scale_map"))
    assert head.scale_map.max_scale == 1.2
    with torch.no_grad():
        last = head.mlp[-1]
        last.bias[2:] = 100.0  # the raw scale far above the bias: the scale sits at the ceiling
        td = actor(env.reset())
    torch.testing.assert_close(td.get(keys.SCALE), torch.full_like(td.get(keys.SCALE), 1.2))
