"""Baseline encoders (CADRL, SARL, RGL, DS-RNN): encoder contract, invariances, exact special cases,
config composition and one PPO update per experiment (docs/baselines.md)."""
from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type

from navidiff import keys
from navidiff.envs import make_env, make_env_config
from navidiff.models import make_actor, make_critic
from navidiff.models.baselines import (
    CADRLEncoder, DSRNNEncoder, RGLEncoder, SARLEncoder, make_cadrl_encoder, make_dsrnn_encoder, make_rgl_encoder,
    make_sarl_encoder, masked_softmax, pair_mlp,
)
from navidiff.objectives.ppo import frames_per_batch
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.on_policy import make_collector, make_loss, make_optimizer, update

from conftest import encoder_inputs

pytestmark = pytest.mark.usefixtures("one_thread")

B, T, N, R, A, D = 3, 4, 5, 9, 7, 16
NAMES = ["cadrl", "dsrnn", "rgl", "sarl"]
BUILDERS = {"cadrl": make_cadrl_encoder, "sarl": make_sarl_encoder, "rgl": make_rgl_encoder, "dsrnn": make_dsrnn_encoder}
SMALL = {"cadrl": {"hidden": [32, 32]}, "sarl": {"mlp1": [32, 24], "mlp2": [32], "attention": [32, 32], "mlp3": [32]},
         "rgl": {"hidden": 32}, "dsrnn": {"edge_size": 24, "embed": 16, "attention": 8}}
NEWEST_FRAME = ("cadrl", "rgl", "sarl")  # encoders that read the newest frame only


def _inputs(seed: int = 0, history: int = T, batch: tuple[int, ...] = (B,)) -> list[Tensor]:
    return encoder_inputs(seed, history, batch, N, R, A)


def _make(name: str, history: int = T, n: int = N, **kw: object) -> torch.nn.Module:
    torch.manual_seed(0)
    return BUILDERS[name](n_agents=n, robot_dim=R, agent_dim=A, history=history, d_model=D, **{**SMALL[name], **kw})


@pytest.fixture(params=NAMES)
def name(request: pytest.FixtureRequest) -> str:
    return request.param


def test_shapes_leading_batch_dims_and_robot_row(name: str) -> None:
    enc = _make(name)
    x = _inputs(batch=(2, 3))
    a, r = enc(*x)
    assert a.shape == (2, 3, N + 1, D) and r.shape == (2, 3, D) and enc.d_model == D
    assert torch.equal(a[..., 0, :], r)
    fa, fr = enc(*[v.flatten(0, 1) for v in x])
    torch.testing.assert_close(a.flatten(0, 1), fa)
    torch.testing.assert_close(r.flatten(0, 1), fr)


def test_permutation_equivariance_over_agents(name: str) -> None:
    enc, x = _make(name), _inputs()
    perm = torch.tensor([3, 0, 4, 2, 1])
    a, r = enc(*x)
    pa, pr = enc(x[0], x[1][..., perm, :], x[2][..., perm], x[3][..., perm])
    torch.testing.assert_close(pr, r, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(pa[:, 1:], a[:, 1:][:, perm], atol=1e-5, rtol=1e-5)


def test_padded_values_do_not_matter_and_padded_rows_are_zero(name: str) -> None:
    enc, x = _make(name), _inputs()
    y = [v.clone() for v in x]
    pad = ~x[2]
    y[1][pad] = 1e6 * torch.randn(int(pad.sum()), A)
    y[3][pad] = True
    a, r = enc(*x)
    b, s = enc(*y)
    assert torch.equal(a, b) and torch.equal(r, s)
    assert (a[:, 1:][~x[2][:, -1]] == 0).all()


def test_a_slot_padded_in_every_frame_acts_as_absent(name: str) -> None:
    """The last slot is padded everywhere: dropping it changes nothing (masking, means and softmaxes)."""
    x = _inputs()
    a, r = _make(name)(*x)
    a2, r2 = _make(name, n=N - 1)(x[0], x[1][..., :-1, :], x[2][..., :-1], x[3][..., :-1])
    torch.testing.assert_close(r2, r, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(a2, a[:, :-1], atol=1e-6, rtol=1e-6)


def test_all_agents_masked_gives_finite_features(name: str) -> None:
    enc, x = _make(name), _inputs()
    x[2] = torch.zeros_like(x[2])
    a, r = enc(*x)
    assert torch.isfinite(a).all() and torch.isfinite(r).all()
    assert (a[:, 1:] == 0).all() and r.abs().sum() > 0
    r.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in enc.parameters() if p.grad is not None)


def test_batch_independence(name: str) -> None:
    enc, x = _make(name), _inputs()
    y = [v.clone() for v in x]
    y[0][1:] += 3.0
    y[1][1:] = torch.randn_like(y[1][1:])
    a, r = enc(*x)
    b, s = enc(*y)
    torch.testing.assert_close(b[0], a[0], atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(s[0], r[0], atol=1e-6, rtol=1e-6)


def test_a_loss_on_robot_feat_reaches_every_parameter(name: str) -> None:
    """With agents present; CADRL's `empty` vector is reached only when some sample has no human."""
    enc = _make(name)
    _, r = enc(*_inputs())
    (r * torch.randn(r.shape, generator=torch.Generator().manual_seed(1))).sum().backward()
    for pname, p in enc.named_parameters():
        if name == "cadrl" and pname == "empty":
            assert p.grad is None or (p.grad == 0).all()
            continue
        # a threshold above rounding: a bias whose gradient is 0 in exact arithmetic (a softmax shift) fails
        assert p.grad is not None and p.grad.abs().amax() > 1e-6, pname
    if name == "cadrl":
        x = _inputs()
        x[2][1] = False  # sample 1 has no agent
        enc.zero_grad()
        enc(*x)[1].sum().backward()
        assert enc.empty.grad.abs().sum() > 0


def test_modes_and_grad_modes_agree_exactly(name: str) -> None:
    """Train/eval and grad/no-grad run the same kernels: PPO's first ratio is exactly 1."""
    enc, x = _make(name), _inputs()
    a, r = enc(*x)
    enc.eval()
    with torch.no_grad():
        b, s = enc(*x)
    assert torch.equal(a, b) and torch.equal(r, s)


@pytest.mark.parametrize("history", [0, 1, 6])
def test_history_lengths(name: str, history: int) -> None:
    enc = _make(name, history=history)
    a, r = enc(*_inputs(history=history))
    assert a.shape == (B, N + 1, D) and r.shape == (B, D) and torch.isfinite(a).all()


def test_flat_inputs_equal_a_one_frame_window(name: str) -> None:
    x = _inputs(history=1)
    a, r = _make(name, history=1)(*x)
    fa, fr = _make(name, history=0)(*[v[:, 0] for v in x])
    torch.testing.assert_close(fa, a)
    torch.testing.assert_close(fr, r)


def test_which_frames_are_read(name: str) -> None:
    """CADRL, SARL, RGL read the newest frame only (equal to flat inputs); DS-RNN depends on older frames."""
    enc, x = _make(name), _inputs()
    y = [v.clone() for v in x]
    y[0][:, :-1] = torch.randn_like(y[0][:, :-1])
    y[1][:, :-1] = torch.randn_like(y[1][:, :-1])
    a, r = enc(*x)
    if name in NEWEST_FRAME:
        assert torch.equal(enc(*y)[1], r)
        fa, fr = _make(name, history=0)(*[v[:, -1] for v in x])
        torch.testing.assert_close(fa, a)
        torch.testing.assert_close(fr, r)
    else:
        assert (enc(*y)[1] - r).abs().amax() > 1e-4


def test_masked_softmax() -> None:
    s = torch.tensor([[1.0, 2.0, 3e38], [0.5, -1.0, 2.0]])
    valid = torch.tensor([[True, True, False], [False, False, False]])
    w = masked_softmax(s, valid)
    torch.testing.assert_close(w[0], torch.tensor([1 / (1 + math.e), math.e / (1 + math.e), 0.0]))
    assert (w[1] == 0).all()


def test_cadrl_sees_the_nearest_non_static_human_only() -> None:
    enc: CADRLEncoder = _make("cadrl")
    x = _inputs()
    x[2][..., 2] = True  # the static obstacle is real everywhere
    x[1][0, -1, 2, :2] = 0.01  # the static obstacle of sample 0 is the closest agent: ignored
    a, r = enc(*x)
    robot, agents, mask, static = (v[:, -1] for v in x)
    for i in range(B):
        dist = [float(agents[i, j, :2].norm()) if mask[i, j] and not static[i, j] else math.inf for j in range(N)]
        j = min(range(N), key=dist.__getitem__)
        token = torch.cat([agents[i, j], static[i, j:j + 1].float()])
        torch.testing.assert_close(r[i], enc.value(torch.cat([robot[i], token])), atol=1e-6, rtol=1e-6)
        rows = [k for k in range(N) if a[i, 1 + k].abs().sum() > 0]
        assert rows == [j] and torch.equal(a[i, 1 + j], r[i])
    x[2] = x[2] & x[3]  # only the static obstacle is left: the learned empty vector takes the agent's place
    a, r = enc(*x)
    torch.testing.assert_close(r, enc.value(torch.cat([x[0][:, -1], enc.empty.expand(B, -1)], -1)))
    assert (a[:, 1:] == 0).all()
    enc_all = _make("cadrl", include_static=True)
    assert enc_all(*x)[0][:, 1 + 2].abs().sum(-1).gt(0).all()  # with include_static the obstacle is the nearest


def test_sarl_with_one_human_pools_its_embedding() -> None:
    enc: SARLEncoder = _make("sarl")
    x = _inputs()
    x[2] = torch.zeros_like(x[2])
    x[2][..., 3] = True  # one real agent: attention weight 1
    a, r = enc(*x)
    torch.testing.assert_close(r, enc.mlp3(torch.cat([x[0][:, -1], a[:, 1 + 3]], -1)), atol=1e-6, rtol=1e-6)
    x[2][..., 3] = False  # none: crowd feature 0
    torch.testing.assert_close(enc(*x)[1], enc.mlp3(torch.cat([x[0][:, -1], torch.zeros(B, D)], -1)))


@pytest.mark.parametrize("sample_first", [True, False])
def test_pair_mlp_equals_the_mlp_on_the_concatenated_input(sample_first: bool) -> None:
    torch.manual_seed(0)
    seq = torch.nn.Sequential(torch.nn.Linear(4 + 3, 6), torch.nn.ReLU(), torch.nn.Linear(6, 2))
    per_agent, per_sample = torch.randn(B, N, 4), torch.randn(B, 3)
    expanded = per_sample.unsqueeze(1).expand(-1, N, -1)
    ref = seq(torch.cat([expanded, per_agent] if sample_first else [per_agent, expanded], -1))
    ref_grad = torch.autograd.grad(ref.square().sum(), seq[0].weight)[0]
    out = pair_mlp(seq, per_agent, per_sample, sample_first)
    torch.testing.assert_close(out, ref)
    torch.testing.assert_close(torch.autograd.grad(out.square().sum(), seq[0].weight)[0], ref_grad)


def test_sarl_scores_read_each_embedding_beside_the_crowd_mean() -> None:
    enc: SARLEncoder = _make("sarl")
    x = _inputs()
    robot, tokens = x[0][:, -1], torch.cat([x[1][:, -1], x[3][:, -1, :, None].float()], -1) * x[2][:, -1, :, None]
    m = x[2][:, -1, :, None].float()
    e = enc.mlp1(torch.cat([robot.unsqueeze(1).expand(-1, N, -1), tokens], -1))  # the concatenations of SARL's paper
    mean = (e * m).sum(1, keepdim=True) / m.sum(1, keepdim=True).clamp_min(1.0)
    scores = enc.attention(torch.cat([e, mean.expand_as(e)], -1)).squeeze(-1)
    crowd = (masked_softmax(scores, x[2][:, -1]).unsqueeze(-1) * enc.mlp2(e) * m).sum(1)
    torch.testing.assert_close(enc(*x)[1], enc.mlp3(torch.cat([robot, crowd], -1)))


def test_rgl_without_agents_is_a_robot_only_graph() -> None:
    x = _inputs()
    x[2] = torch.zeros_like(x[2])
    for skip in (True, False):  # RGL's code (the default) and H' = ReLU(A H W) alone
        enc: RGLEncoder = _make("rgl", skip=skip)
        h = enc.robot_mlp(x[0][:, -1])
        for layer in enc.gcn:
            h = torch.relu(layer(h)) + (h if skip else 0.0)
        torch.testing.assert_close(enc(*x)[1], h)
    assert _make("rgl").skip and not torch.allclose(_make("rgl")(*_inputs())[1], enc(*_inputs())[1])


def test_dsrnn_one_step_without_agents() -> None:
    enc: DSRNNEncoder = _make("dsrnn", history=0)
    x = _inputs(history=0)
    x[2] = torch.zeros_like(x[2])
    robot = x[0]
    u = enc.temporal_rnn(enc.temporal_embed(robot))
    edge = enc.edge_embed(torch.cat([u, torch.zeros(B, D)], -1))
    g = enc.node_rnn(torch.cat([enc.node_embed(robot), edge], -1))
    torch.testing.assert_close(enc(*x)[1], g)


@pytest.mark.parametrize("builder, field, value", [
    (make_cadrl_encoder, "hidden", [32, 0]), (make_sarl_encoder, "mlp1", []), (make_rgl_encoder, "layers", 0),
    (make_dsrnn_encoder, "edge_size", 2.5)])
def test_bad_sizes_fail_with_the_field(builder, field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        builder(n_agents=N, robot_dim=R, agent_dim=A, history=T, **{field: value})


@pytest.mark.parametrize("history", [6, 0])
def test_factory_actor_and_critic_on_tiny_env(name: str, history: int) -> None:
    cfg = make_env_config(["env=tiny", f"model/encoder={name}", f"history={history}", "batch_size=4"])
    assert cfg.model.encoder._target_ == f"navidiff.models.baselines.make_{name}_encoder"
    env = make_env(cfg)
    torch.manual_seed(0)
    actor, critic = make_actor(cfg.model, env), make_critic(cfg.model, env)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        critic(actor(td))
    n, d = env.observation_spec[keys.AGENTS_RC].shape[-2], cfg.model.encoder.d_model
    assert td[keys.ROBOT_FEAT].shape == (4, d)
    assert keys.AGENT_FEAT not in td.keys()  # no PH stage reads it: the actor's encoder stage writes robot_feat only
    enc = actor.module[0].module[0].module.encoder
    obs = [td.get(k) for k in actor.module[0].module[0].in_keys]
    assert enc(*obs)[0].shape == (4, n + 1, d)
    assert name != "rgl" or enc.skip  # model/encoder=rgl builds RGL's code's skip connections (docs/baselines.md)
    assert env.action_spec.is_in(td[keys.ACTION]) and td[keys.STATE_VALUE].shape == (4, 1)
    assert torch.isfinite(td[keys.ACTION_LOG_PROB]).all()


def test_experiments_compose_with_the_navistar_budget(name: str) -> None:
    """experiment=<name> equals experiment=navistar except the encoder node and the experiment name."""
    base, cfg = (OmegaConf.to_container(make_env_config([f"experiment={e}"])) for e in ("navistar", name))
    assert cfg.pop("experiment_name") == name and base.pop("experiment_name") == "navistar"
    encoder = cfg["model"].pop("encoder")
    base["model"].pop("encoder")
    assert cfg == base
    own = OmegaConf.to_container(make_env_config([f"model/encoder={name}"]).model.encoder)
    assert encoder == own and encoder["_target_"] == f"navidiff.models.baselines.make_{name}_encoder"
    assert make_env_config([f"experiment={name}"]).run_dir == f"outputs/{name}/seed0"


def test_one_ppo_update_per_experiment(name: str) -> None:
    cfg = make_env_config(["env=tiny", "env.num_humans=3", f"experiment={name}", "algo.num_envs=4",
                           "algo.rollout_steps=5", "threads=1"])
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    optim = make_optimizer(cfg.algo, loss)
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    before = {k: p.detach().clone() for k, p in loss.named_parameters()}
    stats = update(batch, loss, gae, optim, cfg.algo, torch.Generator().manual_seed(0))
    assert batch.numel() == 20 and stats and all(math.isfinite(v) for v in stats.values())
    unchanged = [k for k, p in loss.named_parameters() if torch.equal(p.detach(), before[k])]
    assert all(k.endswith("empty") for k in unchanged), unchanged  # CADRL's empty vector if every sample had a human


@pytest.mark.parametrize("enc_name", [*NAMES, "star", "mlp"])
def test_an_env_without_agent_slots_gives_robot_only_features(enc_name: str) -> None:
    """N = 0 (no humans, no obstacles configured): every encoder returns finite robot-only features."""
    from navidiff.models.factory import make_mlp_encoder, make_star_encoder

    builders = {**BUILDERS, "star": make_star_encoder, "mlp": make_mlp_encoder}
    torch.manual_seed(0)
    enc = builders[enc_name](n_agents=0, robot_dim=R, agent_dim=A, history=T)
    robot = torch.randn(B, T, R)
    agents, mask = torch.zeros(B, T, 0, A), torch.zeros(B, T, 0, dtype=torch.bool)
    agent_feat, robot_feat = enc(robot, agents, mask, mask)
    assert agent_feat.shape == (B, 1, enc.d_model) and robot_feat.shape == (B, enc.d_model)
    assert torch.isfinite(robot_feat).all() and torch.isfinite(agent_feat).all()
