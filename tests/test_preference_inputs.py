"""Which networks read the preference I_C: actors, the LED initializer, the value critic, the SAC Q-networks."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navidiff import keys
from navidiff.models.diffusion import LeapfrogHead
from navidiff.train.off_policy import make_qvalue
from test_navidiff_actor import _setup

pytestmark = pytest.mark.usefixtures("one_thread")


def _with_preference(td, pref):
    out = td.clone()
    out[keys.PREFERENCE] = torch.tensor(pref, dtype=td[keys.PREFERENCE].dtype).expand_as(td[keys.PREFERENCE]).clone()
    return out


def _deterministic(module, td):
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return module(td.clone())


def test_an_ic_conditioned_actor_moves_with_the_preference_and_navistar_does_not():
    _, env, navidiff, _ = _setup("navidiff", "algo=ppo")
    td = env.reset()
    near, far = _with_preference(td, [0.2, -1.0, 0.6]), _with_preference(td, [0.6, 1.0, 1.0])
    a, b = _deterministic(navidiff, near)[keys.ACTION], _deterministic(navidiff, far)[keys.ACTION]
    assert (a - b).abs().max() > 1e-3  # the PH speed cap (0.6 vs 1.0 of v_pref) and the denoiser read I_C
    _, env, navistar, _ = _setup("navistar")
    td = env.reset()
    a, b = (_deterministic(navistar, _with_preference(td, p))[keys.ACTION] for p in ([0.2, -1.0, 0.6], [0.6, 1.0, 1.0]))
    assert torch.equal(a, b)


def test_led_initializer_reads_ic_only_when_asked():
    feat, anchor = torch.randn(5, 8), torch.randn(5, 2)
    cond_a, cond_b = torch.randn(5, 4), torch.randn(5, 4)
    for init_cond in (False, True):
        torch.manual_seed(0)
        head = LeapfrogHead(feat_dim=8, cond_dim=4, candidates=4, hidden=16, init_cond=init_cond)
        _, lv_a, c_a = head.initialize(feat, anchor, cond_a)
        _, lv_b, c_b = head.initialize(feat, anchor, cond_b)
        if init_cond:
            assert (c_a - c_b).abs().max() > 1e-3 and (lv_a - lv_b).abs().max() > 1e-6
        else:
            assert torch.equal(c_a, c_b) and torch.equal(lv_a, lv_b)
    assert head.f_mu[0].in_features == 8 + 2 + 4  # [anchor, robot_feat, cond]
    with pytest.raises(ValueError, match="init_cond=True\\) needs cond"):
        head.initialize(feat, anchor, None)
    with pytest.raises(ValueError, match="diffusion.init_cond='yes': must be true or false"):
        LeapfrogHead(feat_dim=8, cond_dim=4, init_cond="yes")


@pytest.mark.parametrize("share", [True, False])
def test_value_critic_reads_the_preference_only_when_asked(share):
    for reads in (False, True):
        _, env, actor, critic = _setup("navidiff", "algo=ppo", f"model.critic.share_encoder={str(share).lower()}",
                                       f"model.critic.reads_preference={str(reads).lower()}",
                                       "model.actor.init_reads_cond=true")
        td = env.reset()
        values = []
        for pref in ([0.2, 1.0, 0.6], [0.6, 1.0, 1.0]):  # one side: with side_mirror a side -1 row's V(s) is that
            # of the reflected scene, which differs from the scene's whether or not the critic reads the preference
            x = _deterministic(actor, _with_preference(td, pref))  # writes robot_feat for the shared head
            values.append(_deterministic(critic, x)[keys.STATE_VALUE])
        assert values[0].shape == (6, 1)
        assert (values[0] - values[1]).abs().max() > 1e-6 if reads else torch.equal(values[0], values[1])


def test_sac_q_networks_read_the_preference_only_when_asked():
    for reads in (False, True):
        cfg, env, actor, _ = _setup("navidiff", "algo=rlhf", f"algo.q_reads_preference={str(reads).lower()}")  # SAC's Q
        q = make_qvalue(cfg, env)
        assert (keys.PREFERENCE in q.in_keys) is reads
        td = _deterministic(actor, env.reset())
        out = [_deterministic(q, _with_preference(td, p))["state_action_value"] for p in ([0.2, -1.0, 0.6], [0.6, 1, 1])]
        assert (out[0] - out[1]).abs().max() > 1e-6 if reads else torch.equal(out[0], out[1])
    with pytest.raises(ValueError, match="algo.q_reads_preference=1: must be true or false"):
        cfg.algo.q_reads_preference = 1
        make_qvalue(cfg, env)


def test_passing_side_moves_the_ph_action_only_with_side_force():
    """`model.ph.side_force` > 0: the passing side alone changes ph_action (U_side); at 0 (the default) it does
    not; and a scene whose agents are all static obstacles gets no side force."""
    for force in (0.0, 2.0):
        _, env, actor, _ = _setup("navidiff", f"model.ph.side_force={force}", "model.ph.side_radius=20.0",
                                  "model.actor.side_mirror=false")  # the PH layer's own reading of the side
        td = env.reset()
        left, right = _with_preference(td, [0.25, -1.0, 1.0]), _with_preference(td, [0.25, 1.0, 1.0])
        a, b = (_deterministic(actor, t)[keys.PH_ACTION] for t in (left, right))
        moved = (a - b).abs().amax(-1)
        if force == 0:
            assert torch.equal(a, b)
        else:
            assert (moved > 1e-3).float().mean() > 0.5  # samples with a human ahead within the gate
            static = (keys.HIST, keys.AGENT_IS_STATIC)  # the window the actor reads
            left[static] = torch.ones_like(left[static])
            right[static] = torch.ones_like(right[static])
            a, b = (_deterministic(actor, t)[keys.PH_ACTION] for t in (left, right))
            torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
