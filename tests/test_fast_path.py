"""The fast training path equals the reference on a fixed batch: GAE values, every loss term, the parameters
after one PPO update (`update`: 2 epochs x 2 minibatches), for the three stage choices of the ablation.

Fast: ``model.encoder.fast`` (robot-only last fusion layer, transpose-free temporal attention), ``model.ph.fast``
(robot-row pair terms, closed-form dH/dx), ``algo.value_pass=one`` (one critic pass for V(s) and V(s')).
Reference: the same weights with all three off. float64, so that the tolerances are tight.
"""
from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir

from navidiff import keys
from navidiff.models.factory import make_eps_aux_loss
from navidiff.objectives.ppo import frames_per_batch, write_values
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.on_policy import make_collector, make_loss, make_optimizer, update

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

SMALL = ["env=tiny", "env.num_humans=3", "algo.num_envs=4", "algo.rollout_steps=30", "algo.epochs=2",
         "threads=1", "dtype=float64", "model.encoder.d_model=16", "model.encoder.ffn=32", "seed=5"]
_DIFF = ["experiment=navidiff", "algo=ppo", "pretrain=null", "model.ph.hidden=16", "model.actor.hidden=32",
         "model.actor.candidates=4"]
# name -> overrides; navidiff_mirror: the side-mirrored actor, whose shared-encoder critic reads the canonical frame
STAGES = {"navistar": ["experiment=navistar"], "navistar_ph": ["experiment=navistar_ph", "model.ph.hidden=16"],
          "navidiff": [*_DIFF, "model.actor.side_mirror=false"],
          "navidiff_mirror": [*_DIFF, "model.actor.side_mirror=true"]}
REFERENCE = ["model.encoder.fast=false", "algo.value_pass=two"]


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def _build(overrides: list[str]):
    cfg = _compose(overrides)
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    return cfg, env, actor, critic, loss, gae


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_fast_path_gives_the_reference_losses_and_update(stage: str) -> None:
    base = [*STAGES[stage], *SMALL]
    cfg, env, actor, critic, loss, gae = _build(base)
    has_ph = str(cfg.model.ph._target_).endswith("make_port_hamiltonian")
    ref_over = base + REFERENCE + (["model.ph.fast=false"] if has_ph else [])
    cfg_r, _, actor_r, critic_r, loss_r, gae_r = _build(ref_over)
    actor_r.load_state_dict(actor.state_dict())
    critic_r.load_state_dict(critic.state_dict())
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.get(keys.NEXT).get(keys.DONE).sum() > 0  # the one-pass values meet episode ends

    fast, ref = batch.clone(), batch.clone()
    with torch.no_grad():
        gae(fast)
        gae_r(ref)
    for key in (keys.STATE_VALUE, (keys.NEXT, keys.STATE_VALUE), "advantage", "value_target"):
        torch.testing.assert_close(fast.get(key), ref.get(key), rtol=1e-10, atol=1e-10, msg=str(key))

    mb_f, mb_r = fast.reshape(-1)[:40], ref.reshape(-1)[:40]
    out_f, out_r = loss(mb_f), loss_r(mb_r)
    assert {k for k in out_f.keys() if k.startswith("loss_")} == {k for k in out_r.keys() if k.startswith("loss_")}
    for k in out_r.keys():
        if out_r.get(k).numel() == 1:
            torch.testing.assert_close(out_f.get(k), out_r.get(k), rtol=1e-9, atol=1e-10, msg=k)

    stats = {}
    for name, (c, a, lo, g, data) in {"fast": (cfg, actor, loss, gae, batch.clone()),
                                      "ref": (cfg_r, actor_r, loss_r, gae_r, batch.clone())}.items():
        optim = make_optimizer(c.algo, lo)
        torch.manual_seed(11)  # the diffusion actor's epsilon loss draws from the global generator
        stats[name] = update(data, lo, g, optim, c.algo, torch.Generator().manual_seed(3), make_eps_aux_loss(a))
    for k, v in stats["ref"].items():
        assert stats["fast"][k] == pytest.approx(v, rel=1e-7, abs=1e-9), k
    for (name, p), p_r in zip(loss.named_parameters(), loss_r.parameters()):
        torch.testing.assert_close(p, p_r, rtol=1e-8, atol=1e-10, msg=name)
    start = _build(base)[3].state_dict()  # the update did move the weights
    assert any(not torch.equal(p, start[k]) for k, p in critic.state_dict().items())


def test_write_values_copies_the_next_steps_value_and_evaluates_episode_ends() -> None:
    cfg, env, actor, critic, loss, gae = _build(["experiment=navistar", *SMALL])
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    done = batch.get(keys.NEXT).get(keys.DONE).squeeze(-1)
    with torch.no_grad():
        extra = write_values(batch, critic)
        direct = critic(batch.get(keys.NEXT).select(*critic.in_keys).clone()).get(keys.STATE_VALUE)
    assert extra == int(done.sum()) + int((~done[:, -1]).sum())  # done steps + the last step of each env
    torch.testing.assert_close(batch.get((keys.NEXT, keys.STATE_VALUE)), direct, rtol=1e-10, atol=1e-10)
    with pytest.raises(ValueError, match="envs, steps"):
        write_values(batch.reshape(-1), critic)


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_shared_encoder_loss_equals_the_two_pass_loss_on_one_encoder(stage: str) -> None:
    """``model.critic.share_encoder``: the loss runs the encoder once (the value head reads the robot_feat the
    actor pass wrote); the reference is torchrl's non-functional ClipPPOLoss whose critic is the whole chain
    (encoder run again). Same GAE values, loss terms, gradients and parameters after one update."""
    from torchrl.objectives import ClipPPOLoss

    from navidiff.models.factory import value_head
    from navidiff.objectives.ppo import SharedEncoderPPOLoss

    cfg, env, actor, critic, loss, gae = _build([*STAGES[stage], *SMALL, "model.critic.share_encoder=true"])
    assert isinstance(loss, SharedEncoderPPOLoss)
    head = value_head(critic)
    enc = {id(p) for p in critic[0].parameters()}
    assert enc and enc <= {id(p) for p in actor.parameters()}  # the critic's encoder is the actor's
    assert not {id(p) for p in head.parameters()} & {id(p) for p in actor.parameters()}
    ref = ClipPPOLoss(actor_network=actor, critic_network=critic, functional=False, clip_epsilon=0.2,
                      entropy_bonus=False, critic_coeff=float(cfg.algo.critic_coeff), loss_critic_type="l2",
                      normalize_advantage=False, clip_value=float(cfg.algo.clip_value))
    ref.set_keys(action=keys.ACTION, sample_log_prob=keys.ACTION_LOG_PROB, value=keys.STATE_VALUE)
    assert {id(p) for p in ref.parameters()} == {id(p) for p in loss.parameters()} | enc

    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    assert keys.ROBOT_FEAT in batch.keys()  # written by the collecting actor, read by write_values
    with torch.no_grad():
        gae(batch)
        direct = critic(batch.select(*critic.in_keys).clone()).get(keys.STATE_VALUE)
    torch.testing.assert_close(batch.get(keys.STATE_VALUE), direct, rtol=1e-10, atol=1e-10)

    mb = batch.reshape(-1)[:40]
    grads = {}
    for name, lo in (("shared", loss), ("ref", ref)):
        torch.manual_seed(11)
        out = lo(mb.clone())
        total = out["loss_objective"] + out["loss_critic"]
        params = [p for p in ref.parameters()]
        grads[name] = (out, torch.autograd.grad(total, params, allow_unused=True))
    for k in ("loss_objective", "loss_critic", "kl_approx", "clip_fraction", "explained_variance"):
        torch.testing.assert_close(grads["shared"][0][k], grads["ref"][0][k], rtol=1e-10, atol=1e-12, msg=k)
    n_enc = 0
    for (name, p), g_s, g_r in zip(ref.named_parameters(), grads["shared"][1], grads["ref"][1]):
        assert (g_s is None) == (g_r is None), name
        if g_r is not None:
            torch.testing.assert_close(g_s, g_r, rtol=1e-8, atol=1e-12, msg=name)
            n_enc += id(p) in enc and bool(g_r.abs().sum() > 0)
    assert n_enc > 0  # the value loss's gradient reaches the shared encoder
    # one update each from the same weights: the same parameters (the reference optimises the same tensors)
    start = {k: v.clone() for k, v in actor.state_dict().items()}, {k: v.clone() for k, v in critic.state_dict().items()}
    after = {}
    for name, lo in (("shared", loss), ("ref", ref)):
        actor.load_state_dict(start[0])
        critic.load_state_dict(start[1])
        torch.manual_seed(11)
        update(batch.clone(), lo, gae, make_optimizer(cfg.algo, lo), cfg.algo, torch.Generator().manual_seed(3),
               make_eps_aux_loss(actor))
        after[name] = [p.detach().clone() for p in ref.parameters()]
    for (name, _), p_s, p_r in zip(ref.named_parameters(), after["shared"], after["ref"]):
        torch.testing.assert_close(p_s, p_r, rtol=1e-8, atol=1e-10, msg=name)
    assert any(not torch.equal(p, start[1][k]) for k, p in critic.state_dict().items())


def test_shared_encoder_loss_fails_when_the_critic_would_read_stale_features() -> None:
    """The collected robot_feat is dropped before the loss: garbage in it changes nothing, and a value head run
    without the actor pass fails."""
    from navidiff.models.factory import value_head

    cfg, env, actor, critic, loss, gae = _build(["experiment=navistar", *SMALL, "model.critic.share_encoder=true"])
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    with torch.no_grad():
        gae(batch)
    mb = batch.reshape(-1)[:40]
    stale = mb.clone()
    stale.set(keys.ROBOT_FEAT, torch.full_like(stale.get(keys.ROBOT_FEAT), 7.0))
    clean, garbage = loss(mb.clone()), loss(stale)
    for k in ("loss_objective", "loss_critic", "explained_variance"):
        torch.testing.assert_close(garbage[k], clean[k], rtol=0, atol=0, msg=k)
    with pytest.raises(KeyError):
        value_head(critic)(mb.exclude(keys.ROBOT_FEAT))
    with pytest.raises(ValueError, match="needs the actor"):
        from navidiff.models.factory import make_critic

        make_critic(cfg.model, env)
