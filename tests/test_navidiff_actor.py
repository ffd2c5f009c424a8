"""The NaviDIFF stages composed from config on a real env: keys, anchoring, medoid, PPO / SAC gradients."""
from __future__ import annotations

import warnings

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ValueOperator
from torchrl.objectives import SACLoss

from navidiff import keys
from navidiff.models.diffusion import LeapfrogHead
from navidiff.models.factory import make_eps_aux_loss
from navidiff.models.port_hamiltonian import PortHamiltonianLayer
from navidiff.models.stages import to_pre_tanh
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.on_policy import make_loss, update

from conftest import REPO_ROOT

SMALL = ["env=tiny", "env.num_humans=3", "algo.num_envs=6", "algo.rollout_steps=5", "threads=1",
         "model.encoder.d_model=16", "model.encoder.heads=2", "model.encoder.ffn=32"]


pytestmark = pytest.mark.usefixtures("one_thread")


def _setup(experiment: str, *extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"experiment={experiment}", *SMALL, *extra])
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    return cfg, env, actor, critic


def _box(env) -> tuple[torch.Tensor, torch.Tensor]:
    space = env.action_spec.space
    return space.low[0], space.high[0]


def test_navidiff_actor_writes_every_stage_key_and_acts_at_the_medoid() -> None:
    cfg, env, actor, _ = _setup("navidiff")
    td = env.reset()
    with torch.no_grad():
        actor(td)
    b, k = 6, cfg.model.actor.candidates
    assert td[keys.COND].shape == (b, 3 + 2 * cfg.model.actor.cond_width)
    assert td[keys.PH_ACTION].shape == td[keys.PH_FORCE].shape == (b, 2) and td[keys.PH_ENERGY].shape == (b,)
    v_max = td[keys.ROBOT_RC][:, 1] * td[keys.PREFERENCE][:, 2]
    assert (torch.linalg.vector_norm(td[keys.PH_ACTION], dim=-1) <= v_max + 1e-5).all()
    assert td[keys.CAND_ACTIONS].shape == (b, k, 2) and td[keys.LED_MU].shape == (b, 2)
    # at initialisation the initializer mean is exactly the PH anchor (zero-initialised residual)
    low, high = _box(env)
    torch.testing.assert_close(td[keys.LED_MU], to_pre_tanh(td[keys.PH_ACTION], low, high))
    # deterministic action: one of the candidates (the medoid), squashed into the box
    squashed = low + (high - low) * (torch.tanh(td[keys.CAND_ACTIONS]) + 1) / 2
    dist = torch.linalg.vector_norm(squashed[:, :, None] - squashed[:, None], dim=-1).sum(-1)
    medoid = squashed[torch.arange(b), dist.argmin(-1)]
    torch.testing.assert_close(td[keys.ACTION], medoid)
    assert env.action_spec.is_in(td[keys.ACTION])


def test_navistar_ph_head_starts_at_the_ph_action() -> None:
    _, env, actor, _ = _setup("navistar_ph")
    td = env.reset()
    with torch.no_grad():
        actor(td)
    low, high = _box(env)
    anchor = to_pre_tanh(td[keys.PH_ACTION], low, high)
    expected = 3.0 * torch.tanh(anchor / 3.0)  # loc_bound 3, residual ~0 at init (out_gain 0.01)
    assert (td[keys.LOC] - expected).abs().max() < 0.05
    assert (td[keys.PH_ACTION].norm(dim=-1) > 0.5).all()  # an idle robot is driven towards its goal


def _grad_norms(module: nn.Module, types: tuple[type, ...]) -> dict[str, float]:
    out = {}
    for t in types:
        sub = next(m for m in module.modules() if isinstance(m, t))
        out[t.__name__] = sum(float(p.grad.abs().sum()) for p in sub.parameters() if p.grad is not None)
    return out


def test_ppo_update_reaches_encoder_ph_and_diffusion_with_the_eps_loss() -> None:
    cfg, env, actor, critic = _setup("navidiff", "algo=ppo")  # the pre-training stage
    loss, gae = make_loss(cfg, actor, critic)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch = env.rollout(5, actor, break_when_any_done=False)
    with torch.no_grad():
        gae(batch)
    flat = batch.reshape(-1)
    out = loss(flat)
    assert abs(float(out["kl_approx"])) < 1e-4  # first pass: the recomputed log-prob equals the stored one
    aux = make_eps_aux_loss(actor)
    total = out["loss_objective"] + out["loss_critic"] + aux(flat)
    total.backward()
    norms = _grad_norms(actor, (PortHamiltonianLayer, LeapfrogHead))
    assert all(v > 0 and v == v for v in norms.values()), norms
    ph = next(m for m in actor.modules() if isinstance(m, PortHamiltonianLayer))
    assert ph.res_net[0].weight.grad.abs().sum() > 0 or ph.agent_head[0].weight.grad.abs().sum() > 0
    enc = actor.module[0].module[0].module  # the actor's own encoder
    assert sum(float(p.grad.abs().sum()) for p in enc.parameters() if p.grad is not None) > 0
    # the whole update loop, with the auxiliary loss logged
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    stats = update(batch, loss, gae, optim, cfg.algo, torch.Generator().manual_seed(0), aux)
    assert stats["loss_eps"] > 0 and all(v == v for v in stats.values())


def test_sac_loss_runs_on_the_navidiff_actor() -> None:
    _, env, actor, _ = _setup("navidiff")
    q_net = nn.Sequential(nn.Linear(9 + 2, 32), nn.Tanh(), nn.Linear(32, 1))
    qvalue = ValueOperator(TensorDictModule(lambda r, a: q_net(torch.cat([r[..., -1, :], a], -1)),
                                            in_keys=[(keys.HIST, keys.ROBOT_RC), keys.ACTION],
                                            out_keys=["state_action_value"]).module,
                           in_keys=[(keys.HIST, keys.ROBOT_RC), keys.ACTION], out_keys=["state_action_value"])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(3, actor, break_when_any_done=False).reshape(-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sac = SACLoss(actor, qvalue, loss_function="l2", alpha_init=0.1, target_entropy=-2)
        out = sac(td)
    for name in ("loss_actor", "loss_qvalue", "loss_alpha"):
        assert torch.isfinite(out[name]), name
    out["loss_actor"].backward()
    norms = _grad_norms(actor, (PortHamiltonianLayer, LeapfrogHead))
    assert all(v > 0 for v in norms.values()), norms
