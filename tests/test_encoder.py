"""Encoder invariants (model_design.md 2.3): equivariance, padding, causality, masking, batches, gradients."""
from __future__ import annotations

import pytest
import torch
from torch import Tensor

from navidiff.models.encoder import AttentionBlock, MLPEncoder, SpatialTemporalEncoder
from navidiff.models.heads import robot_features

from conftest import encoder_inputs

B, T, N, R, A = 3, 4, 5, 9, 7


def _inputs(seed: int = 0, history: int = T, batch: tuple[int, ...] = (B,)) -> list[Tensor]:
    return encoder_inputs(seed, history, batch, N, R, A)


def _star(**kw: object) -> SpatialTemporalEncoder:
    torch.manual_seed(0)
    return SpatialTemporalEncoder(N, R, A, T, d_model=16, heads=2, ffn=32, **kw)


def _mlp(history: int = T) -> MLPEncoder:
    torch.manual_seed(0)
    return MLPEncoder(N, R, A, history, d_model=16, hidden=32)


ENCODERS = {
    "star": _star,
    "star_reference": lambda: _star(fast=False),
    "star_stacked": lambda: _star(stacked=True, temporal_layers=2),
    "mlp": _mlp,
}


@pytest.fixture(params=sorted(ENCODERS))
def encoder(request: pytest.FixtureRequest) -> torch.nn.Module:
    return ENCODERS[request.param]()


def test_shapes_and_leading_batch_dims(encoder: torch.nn.Module) -> None:
    x = _inputs(batch=(2, 3))
    agent_feat, robot_feat = encoder(*x)
    assert agent_feat.shape == (2, 3, N + 1, 16) and robot_feat.shape == (2, 3, 16)
    flat_a, flat_r = encoder(*[v.flatten(0, 1) for v in x])
    torch.testing.assert_close(agent_feat.flatten(0, 1), flat_a)
    torch.testing.assert_close(robot_feat.flatten(0, 1), flat_r)


def test_permutation_equivariance_over_agents(encoder: torch.nn.Module) -> None:
    x = _inputs()
    perm = torch.tensor([3, 0, 4, 2, 1])
    px = [x[0], x[1][..., perm, :], x[2][..., perm], x[3][..., perm]]
    a, r = encoder(*x)
    pa, pr = encoder(*px)
    torch.testing.assert_close(pr, r, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(pa[:, 0], a[:, 0], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(pa[:, 1:], a[:, 1:][:, perm], atol=1e-5, rtol=1e-5)


def test_padded_agents_values_do_not_matter(encoder: torch.nn.Module) -> None:
    x = _inputs()
    y = [v.clone() for v in x]
    pad = ~x[2]
    y[1][pad] = 1e6 * torch.randn(int(pad.sum()), A)
    y[3][pad] = True
    a, r = encoder(*x)
    b, s = encoder(*y)
    assert torch.equal(a, b) and torch.equal(r, s)
    assert (a[:, 1:][~x[2][:, -1]] == 0).all()  # padded rows of the current frame are exactly 0


def test_all_agents_masked_gives_finite_features(encoder: torch.nn.Module) -> None:
    x = _inputs()
    x[2] = torch.zeros_like(x[2])
    a, r = encoder(*x)
    assert torch.isfinite(a).all() and torch.isfinite(r).all()
    assert (a[:, 1:] == 0).all() and r.abs().sum() > 0


def test_batch_independence(encoder: torch.nn.Module) -> None:
    x = _inputs()
    y = [v.clone() for v in x]
    y[0][1:] += 3.0
    y[1][1:] = torch.randn_like(y[1][1:])
    a, r = encoder(*x)
    b, s = encoder(*y)
    torch.testing.assert_close(b[0], a[0], atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(s[0], r[0], atol=1e-6, rtol=1e-6)
    single = encoder(*[v[:1] for v in x])
    torch.testing.assert_close(single[1][0], r[0], atol=1e-6, rtol=1e-6)


def test_every_parameter_gets_a_gradient(encoder: torch.nn.Module) -> None:
    a, r = encoder(*_inputs())
    g = torch.Generator().manual_seed(1)
    (a * torch.randn(a.shape, generator=g)).sum().add((r * torch.randn(r.shape, generator=g)).sum()).backward()
    for name, p in encoder.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_modes_and_grad_modes_agree_exactly(encoder: torch.nn.Module) -> None:
    """Train/eval and grad/no-grad run the same kernels: PPO's first ratio is exactly 1."""
    x = _inputs()
    a, r = encoder(*x)
    encoder.eval()
    with torch.no_grad():
        b, s = encoder(*x)
        c, _ = encoder(*x)
    assert torch.equal(a, b) and torch.equal(r, s) and torch.equal(b, c)


@pytest.mark.parametrize("stacked", [False, True])
def test_star_causal_over_frames(stacked: bool) -> None:
    enc = _star(stacked=stacked, temporal_layers=2)
    x = _inputs()
    y_f = enc.frames(*x)
    assert y_f.shape == (B, T, N + 1, 16)
    torch.testing.assert_close(y_f[:, -1], enc(*x)[0], atol=1e-5, rtol=1e-5)
    for t in range(T):
        y = [v.clone() for v in x]
        y[0][:, t] += 1.0
        y[1][:, t] += 1.0
        z_f = enc.frames(*y)
        torch.testing.assert_close(z_f[:, :t], y_f[:, :t], atol=1e-6, rtol=1e-6)
        assert (z_f[:, t:] - y_f[:, t:]).abs().amax(dim=(0, 2, 3)).min() > 1e-4  # frames >= t do change


def test_star_temporal_block_is_causal_directly() -> None:
    block = AttentionBlock(8, 2, 16)
    x = torch.randn(4, T, 8)
    causal = torch.ones(T, T, dtype=torch.bool).tril()
    y = block(x, causal)
    x2 = x.clone()
    x2[:, 2] += 5.0
    y2 = block(x2, causal)
    torch.testing.assert_close(y2[:, :2], y[:, :2])
    assert not torch.allclose(y2[:, 2:], y[:, 2:])
    torch.testing.assert_close(block(x, causal, last_only=True), y[:, -1:], atol=1e-6, rtol=1e-6)


def test_mlp_reads_the_last_frame_and_flat_inputs() -> None:
    enc, flat = _mlp(), _mlp(history=0)
    x = _inputs()
    y = [v.clone() for v in x]
    y[0][:, :-1] = torch.randn_like(y[0][:, :-1])
    y[1][:, :-1] = torch.randn_like(y[1][:, :-1])
    a, r = enc(*x)
    assert torch.equal(enc(*y)[1], r)
    fa, fr = flat(*[v[:, -1] for v in x])
    torch.testing.assert_close(fa, a)
    torch.testing.assert_close(fr, r)


def test_star_flat_inputs_read_as_one_frame() -> None:
    torch.manual_seed(0)
    enc = SpatialTemporalEncoder(N, R, A, 0, d_model=16, heads=2, ffn=32)
    a, r = enc(*_inputs(history=0))
    assert a.shape == (B, N + 1, 16) and r.shape == (B, 16) and torch.isfinite(a).all()


def test_star_robot_feat_is_the_robot_row() -> None:
    a, r = _star()(*_inputs())
    assert torch.equal(a[:, 0], r)


def test_bad_sizes_fail_with_the_field() -> None:
    with pytest.raises(ValueError, match="d_model=10.*heads=4"):
        SpatialTemporalEncoder(N, R, A, T, d_model=10, heads=4)


def test_robot_features_equal_the_robot_row_of_forward(encoder: torch.nn.Module) -> None:
    x = _inputs()
    torch.testing.assert_close(robot_features(encoder, *x), encoder(*x)[1], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("stacked,temporal,fusion", [(False, 1, 1), (False, 2, 2), (True, 1, 1), (True, 2, 1)])
def test_star_fast_path_equals_reference(stacked: bool, temporal: int, fusion: int) -> None:
    """Fast path (robot-only last fusion layer, transpose-free temporal attention, type rows by selection)
    == the reference SDPA path: outputs and every parameter's gradient, in float64."""
    torch.manual_seed(0)
    enc = SpatialTemporalEncoder(N, R, A, T, d_model=16, heads=2, ffn=32, temporal_layers=temporal,
                                 fusion_layers=fusion, stacked=stacked).double()
    x = [v.double() if v.is_floating_point() else v for v in _inputs(seed=3)]
    x[3] = x[3].double()
    w = torch.randn(B, N + 1, 16, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    res = {}
    for fast in (True, False):
        enc.fast = fast
        enc.zero_grad()
        agent_feat, robot_feat = enc(*x)
        robot_only = enc.robot_features(*x)
        ((agent_feat * w).sum() + robot_only.pow(2).sum()).backward()
        res[fast] = (agent_feat, robot_feat, robot_only, {n: p.grad.clone() for n, p in enc.named_parameters()})
    for got, want in zip(res[True][:3], res[False][:3]):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    for name, grad in res[False][3].items():
        torch.testing.assert_close(res[True][3][name], grad, rtol=1e-10, atol=1e-12, msg=name)


def test_last_frame_query_equals_last_only_attention() -> None:
    torch.manual_seed(0)
    block = AttentionBlock(8, 2, 16).double()
    x = torch.randn(3, T, 4, 8, dtype=torch.float64)  # (B, T, M, d)
    valid = torch.rand(3, T, 4) > 0.4
    causal = torch.ones(T, T, dtype=torch.bool).tril()
    seq = x.transpose(1, 2).reshape(12, T, 8)
    allowed = (valid.transpose(1, 2).reshape(12, 1, 1, T) | torch.eye(T, dtype=torch.bool)) & causal
    want = block(seq, allowed, last_only=True)[:, 0].reshape(3, 4, 8)
    torch.testing.assert_close(block.last_frame_query(x, valid), want, rtol=1e-12, atol=1e-12)
