"""The SAC actor's anchor to the pre-trained policy (navidiff.train.anchor; issue 15 scope 3)."""
from __future__ import annotations

import math
import re

import pytest
import torch
from hydra import compose, initialize_config_dir

from navidiff import keys
from navidiff.models.mirror import SideMirror
from navidiff.train.anchor import COEFF_MIN, PolicyAnchor, component_actions
from navidiff.train.checkpoint import checkpoint_digest, load_checkpoint, warm_start
from navidiff.train.logging import CSVWriter
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.pipeline import run_training

from conftest import REPO_ROOT
from test_rlhf_pipeline import TINY

pytestmark = pytest.mark.usefixtures("one_thread")


def _cfg(*extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*TINY, *extra])


def _actor_and_states(cfg, steps: int = 6):
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    with torch.no_grad():
        td = env.rollout(steps, actor, break_when_any_done=False).reshape(-1)
    return env, actor, td


def test_anchor_term_and_its_dual_step_by_hand(tmp_path) -> None:
    """D is the mean over frames and K components of ||tanh(z) - tanh(z_pre)||^2: 0 at the copy, the hand value
    after a shift of one output bias; the weight's log rises by Adam's first step (lr) when D > bound^2 and falls
    when D < bound^2; the PI weight adds kp * (D / bound^2 - 1) to it above the bound."""
    cfg = _cfg(f"run_dir={tmp_path}")
    _, actor, td = _actor_and_states(cfg)
    anchor = PolicyAnchor(actor, actor, coeff=2.0, bound=0.01, lr=0.1)
    pi = PolicyAnchor(actor, actor, coeff=2.0, bound=1.0, lr=0.1, kp=0.5)  # the PI weight (bound set below)
    td = anchor.label(td)
    stages = actor.module[0]
    if isinstance(stages, SideMirror):  # model.actor.side_mirror=true wraps the stages
        stages = stages.module
    assert td.get(keys.ANCHOR_LOC).shape == (td.numel(), stages[-2].module.head.candidates, 2)
    loss, loss_coeff, stats = anchor.loss(td)
    assert float(loss.detach()) == 0.0 and stats["anchor_rms"] == 0.0
    anchor.step(loss_coeff)  # D = 0 < bound^2: the weight's log falls by lr (Adam's first step)
    assert math.log(anchor.coeff) == pytest.approx(math.log(2.0) - 0.1, abs=2e-5)  # Adam: lr g / (|g| + 1e-8)
    z_pre = actor.get_dist_params(td.copy()).get(keys.CAND_ACTIONS)
    head = next(m for m in actor.modules() if type(m).__name__ == "LeapfrogHead")
    with torch.no_grad():
        for p in head.parameters():
            p.mul_(1.05)  # any change of the LED head moves the candidates
    z = actor.get_dist_params(td.copy()).get(keys.CAND_ACTIONS)
    hand = (torch.tanh(z) - torch.tanh(z_pre)).pow(2).sum(-1).mean()
    assert float(hand.detach()) > 0.01 ** 2
    loss, loss_coeff, stats = anchor.loss(td)
    assert float(loss.detach()) == pytest.approx(anchor.coeff * float(hand.detach()), rel=1e-5)
    assert stats["anchor_rms"] == pytest.approx(float(hand.detach().sqrt()), rel=1e-5)
    # the PI weight: exp(log 2 + kp * max(0, D / bound^2 - 1)) applied to the minibatch; the dual variable itself
    # moves only by its step; below the bound the weight is the dual variable's
    pi.bound = float(hand.detach().sqrt()) / math.sqrt(3.0)  # D / bound^2 = 3
    loss_pi, _, stats_pi = pi.loss(td)
    assert stats_pi["anchor_coeff"] == pytest.approx(2.0 * math.exp(0.5 * 2.0), rel=1e-5)
    assert float(loss_pi.detach()) == pytest.approx(2.0 * math.exp(1.0) * float(hand.detach()), rel=1e-5)
    assert pi.coeff == pytest.approx(2.0)
    pi.bound = 10.0
    assert pi.loss(td)[2]["anchor_coeff"] == pytest.approx(2.0)
    before = math.log(anchor.coeff)
    anchor.step(loss_coeff)  # D > bound^2: rises
    assert math.log(anchor.coeff) > before
    torch.testing.assert_close(component_actions(anchor.frozen, td), torch.tanh(z_pre))  # the copy stays frozen
    anchor.log_coeff.data.fill_(-50.0)
    anchor.step(anchor.loss(td)[1])
    assert anchor.coeff == pytest.approx(COEFF_MIN)  # clamped


@pytest.mark.parametrize("field,value,message", [
    ("algo.anchor_coeff", -1, r"algo.anchor_coeff=-1: must be a number >= 0"),
    ("algo.anchor_bound", 0, r"algo.anchor_bound=0: must be null \(fixed algo.anchor_coeff\) or a number > 0"),
    ("algo.anchor_lr", 0, r"algo.anchor_lr=0: must be a number > 0"),
    ("algo.anchor_kp", -1, r"algo.anchor_kp=-1: must be a number >= 0"),
])
def test_anchor_fields_are_checked_at_start_up(tmp_path, field, value, message) -> None:
    with pytest.raises(ValueError, match=message):
        run_training(_cfg(f"run_dir={tmp_path}", "algo.anchor_coeff=1.0", f"{field}={value}"))
    assert not (tmp_path / "pretrain").exists()  # raised before the PPO stage


def test_anchor_needs_a_pretrained_policy(tmp_path) -> None:
    """algo=rlhf anchors by default (anchor_coeff 10, bound 0.2); without a pre-trained policy that is an error."""
    with pytest.raises(ValueError, match=r"algo.anchor_coeff=10.0: the anchor needs a pre-trained policy"):
        run_training(_cfg(f"run_dir={tmp_path}", "pretrain=null"))
    with pytest.raises(ValueError, match=r"algo.anchor_coeff=1.0: the anchor needs a pre-trained policy"):
        run_training(_cfg(f"run_dir={tmp_path}", "pretrain=null", "algo.anchor_coeff=1.0"))
    with pytest.raises(ValueError, match=r"algo.anchor_bound is set but algo.anchor_coeff=0"):
        run_training(_cfg(f"run_dir={tmp_path}", "algo.anchor_coeff=0", "algo.anchor_bound=0.1"))


def _deviation(cfg, pretrained: str, tuned: str) -> tuple[float, float]:
    """RMS distance of the fine-tuned actor to the pre-trained one on fresh states of the pre-trained policy:
    of the component actions (what the anchor bounds) and of the deterministic (deployed) normalised action."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env, pre, _ = _actor_and_states(cfg, 1)
    post, _ = make_models(cfg, env)
    warm_start(pretrained, {"actor": pre})
    warm_start(tuned, {"actor": post})
    torch.manual_seed(1)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(30, pre, break_when_any_done=False).reshape(-1)
        comp = (component_actions(post, td) - component_actions(pre, td)).pow(2).sum(-1).mean().sqrt()
        act = (post(td.copy()).get(keys.ACTION) - pre(td.copy()).get(keys.ACTION)).pow(2).sum(-1).mean().sqrt()
    return float(comp), float(act)  # the tiny env's box is [-1, 1]^2: actions are already normalised


def test_anchored_actor_stays_within_its_bound_where_plain_sac_drifts(tmp_path, monkeypatch, capsys) -> None:
    """Both from the same PPO checkpoint, actor_lr 1e-3 so that plain SAC moves far in 36 actor updates (measured:
    RMS 1.20 of the component actions, 1.22 of the deployed action); the PI weight holds the components at the
    bound 0.1 (measured on fresh states 0.101; the deployed medoid, which the bound does not cover exactly, 0.111),
    where plain dual ascent (algo.anchor_kp=0) let them drift to 0.140 (its weight wound down from 10 to 0.8 while
    the bound was slack and climbed back too late).
    The anchored run is stopped after 10 iterations and resumed: the anchor's weight travels in the checkpoint."""
    monkeypatch.setenv("WANDB_MODE", "disabled")
    common = ["algo.actor_lr=1e-3", "train.final_eval=false"]
    plain, anchored = tmp_path / "plain", tmp_path / "anchored"
    run_training(_cfg(f"run_dir={plain}", "algo.anchor_coeff=0", "algo.anchor_bound=null", *common))  # plain SAC
    pre = str(plain / "pretrain" / "checkpoint.pt")
    args = [f"run_dir={anchored}", "pretrain=null", f"algo.init_from={pre}", "algo.anchor_coeff=10.0",
            "algo.anchor_bound=0.1", "algo.anchor_lr=0.1", *common]  # algo.anchor_kp: the default 1
    first = run_training(_cfg(*args, "train.max_iterations=10"))
    saved = load_checkpoint(anchored / "checkpoint.pt")
    assert not first["finished"] and saved["anchor"]["log_coeff"].item() != pytest.approx(math.log(10.0))
    capsys.readouterr()
    assert run_training(_cfg(*args))["finished"]
    restored = re.search(r"resumed \S+ at iteration 10 .*digest ([0-9a-f]+)", capsys.readouterr().out)
    assert restored and restored.group(1) == checkpoint_digest(saved)
    rows = CSVWriter(anchored / "train.csv").rows()
    assert [int(r["iteration"]) for r in rows] == list(range(1, 21)) and all(r["anchor_rms"] for r in rows[2:])  # Q warm-up: 4 updates
    cfg = _cfg(f"run_dir={tmp_path}")
    comp_plain, act_plain = _deviation(cfg, pre, str(plain / "checkpoint.pt"))
    comp, act = _deviation(cfg, pre, str(anchored / "checkpoint.pt"))
    assert comp_plain > 0.8 and act_plain > 0.6
    assert comp <= 0.11 and act <= 0.125  # 10 % over the bound: the controller holds D at bound^2 on its minibatches
