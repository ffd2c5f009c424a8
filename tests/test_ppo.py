"""PPO objective: NaviSTAR's values and loss formula, ratio 1 / KL 0 on the first minibatch."""
from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, open_dict

from navidiff import keys
from navidiff.objectives.ppo import check_algo, frames_per_batch, make_ppo_loss, normalize_advantage
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.on_policy import make_collector

from conftest import REPO_ROOT

CONF = REPO_ROOT / "conf"
TINY = ["env=tiny", "model/encoder=mlp", "algo.num_envs=8", "algo.rollout_steps=10", "seed=3"]


def _compose(overrides: list[str]) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def _collect(cfg: DictConfig):
    """Real mlp actor / critic / loss on ``cfg``'s tiny env (seed 0) and one collected batch."""
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_ppo_loss(cfg.algo, actor, critic)
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    return actor, critic, loss, gae, batch


@pytest.fixture(scope="module")
def setup():
    """Tiny env + real mlp actor/critic + loss, one collected batch with GAE and batch normalisation."""
    cfg = _compose(TINY)
    actor, critic, loss, gae, batch = _collect(cfg)
    with torch.no_grad():
        gae(batch)
    flat = batch.reshape(-1)
    normalize_advantage(flat)
    return cfg, actor, critic, loss, gae, flat


def test_algo_defaults_are_navistar() -> None:
    """design.md section 6 / NaviSTAR's crowd_nav/configs/config.py, value by value."""
    a = _compose([]).algo
    assert (a.clip_epsilon, a.epochs, a.minibatches, a.rollout_steps) == (0.2, 5, 2, 50)
    assert (a.gamma, a.lmbda, a.entropy_coeff, a.loss_critic_type) == (0.99, 0.95, 0.0, "l2")
    assert (a.normalize_advantage, a.clip_value, a.max_grad_norm) == (True, 0.2, 0.5)
    assert (a.lr, a.adam_eps, a.anneal_lr) == (4e-5, 1e-5, False)
    # NaviSTAR: value_loss_coef 0.5 times its 0.5 * MSE; torchrl's "l2" is the plain MSE
    assert a.critic_coeff == 0.25


def test_loss_is_built_with_navistar_settings(setup) -> None:
    cfg, actor, critic, loss, gae, _ = setup
    assert loss.entropy_bonus is False  # entropy_coeff 0: no entropy term at all (torchrl default 0.01)
    assert float(loss.critic_coeff) == 0.25 and loss.loss_critic_type == "l2"
    assert float(loss.clip_value) == pytest.approx(0.2) and loss.normalize_advantage is False  # done per batch instead
    assert loss.tensor_keys.sample_log_prob == actor.log_prob_keys[0] == keys.ACTION_LOG_PROB
    assert loss.tensor_keys.value == critic.out_keys[0] == gae.tensor_keys.value
    assert loss.tensor_keys.action == keys.ACTION
    assert (float(gae.gamma), float(gae.lmbda)) == pytest.approx((0.99, 0.95))


def test_first_minibatch_has_ratio_one_and_zero_kl(setup) -> None:
    _, actor, _, loss, _, flat = setup
    mb = flat[: flat.numel() // 2]
    out = loss(mb)
    assert abs(float(out["kl_approx"])) < 1e-6
    assert float(out["mean_ratio"]) == pytest.approx(1.0, abs=1e-6)
    assert float(out["max_ratio"]) == pytest.approx(1.0, abs=1e-5)
    assert float(out["clip_fraction"]) == 0.0
    # the same from the distribution itself: log pi(a|s) now == stored behaviour log-prob
    with torch.no_grad():
        log_prob = actor.get_dist(mb.clone()).log_prob(mb[keys.ACTION])
    assert torch.allclose(log_prob, mb[keys.ACTION_LOG_PROB], atol=1e-5)


def test_loss_equals_navistar_formula(setup) -> None:
    """Perturb both nets so ratios and values move, then rebuild NaviSTAR's loss by hand."""
    _, actor, critic, loss, _, flat = setup
    mb = flat[: flat.numel() // 2].clone()
    saved = [p.detach().clone() for p in loss.parameters()]
    try:
        with torch.no_grad():
            for p in loss.parameters():
                p.add_(0.3 * torch.randn_like(p))
        out = loss(mb).detach()
        with torch.no_grad():
            adv = mb["advantage"]
            log_prob = actor.get_dist(mb.clone()).log_prob(mb[keys.ACTION])
            ratio = (log_prob - mb[keys.ACTION_LOG_PROB]).exp().unsqueeze(-1)
            policy = -torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv).mean()
            v_old, ret = mb[keys.STATE_VALUE], mb["value_target"]
            v = critic(mb.clone())[keys.STATE_VALUE]
            v_clip = v_old + (v - v_old).clamp(-0.2, 0.2)
            value = 0.5 * torch.max((v - ret) ** 2, (v_clip - ret) ** 2).mean()  # NaviSTAR value_loss
        assert "loss_entropy" not in out.keys()
        assert float(out["clip_fraction"]) > 0 and float(out["value_clip_fraction"]) > 0  # both clips active
        assert float(out["loss_objective"]) == pytest.approx(float(policy), rel=1e-4, abs=1e-6)
        assert float(out["loss_critic"]) == pytest.approx(0.5 * float(value), rel=1e-4)  # value_loss_coef 0.5
    finally:
        with torch.no_grad():
            for p, s in zip(loss.parameters(), saved):
                p.copy_(s)


def test_batch_advantage_normalisation(setup) -> None:
    adv = setup[-1]["advantage"]
    assert float(adv.mean()) == pytest.approx(0.0, abs=1e-5)
    assert float(adv.std()) == pytest.approx(1.0, abs=1e-3)  # std + 1e-5 in the denominator


@pytest.mark.parametrize(("field", "value"), [("loss_critic_type", "huber"), ("clip_epsilon", 1.5),
                                              ("minibatches", 0), ("entropy_coeff", -0.1), ("lr", 0.0),
                                              ("name", "sac"), ("target_kl", 0.0), ("target_kl", "tight")])
def test_bad_algo_values_fail_with_field_and_value(field: str, value: object) -> None:
    algo = _compose(TINY).algo
    with open_dict(algo):
        algo[field] = value
    with pytest.raises(ValueError, match=f"algo.{field}="):
        check_algo(algo)


def test_target_kl_stops_an_iterations_updates_past_its_bound() -> None:
    """``algo.target_kl``: the updates stop at the first minibatch whose approximate KL to the collecting policy
    exceeds 1.5 x target_kl (never before the first update); null makes every epoch x minibatch update; a bound
    no step reaches changes nothing."""
    from navidiff.train.on_policy import make_optimizer, update

    cfg = _compose([*TINY, "algo.epochs=4", "algo.minibatches=4", "algo.lr=0.05"])  # large steps: the KL grows fast
    _, _, loss, gae, batch = _collect(cfg)
    start = {k: v.clone() for k, v in loss.state_dict().items()}
    runs = {}
    for target in (None, 1e-6, 1e6):
        loss.load_state_dict(start)
        algo = cfg.algo.copy()
        with open_dict(algo):
            algo.target_kl = target
        runs[target] = update(batch.clone(), loss, gae, make_optimizer(algo, loss), algo, torch.Generator().manual_seed(1))
        runs[target]["weights"] = [p.detach().clone() for p in loss.parameters()]
    assert runs[None]["updates"] == 16 and runs[1e6]["updates"] == 16
    assert runs[1e-6]["updates"] == 1  # the second minibatch already reads a KL above 1.5e-6
    for a, b in zip(runs[None]["weights"], runs[1e6]["weights"]):
        torch.testing.assert_close(a, b)
    assert any(not torch.equal(a, b) for a, b in zip(runs[None]["weights"], runs[1e-6]["weights"]))
