"""LED head: schedule vs closed form, the 0-based reverse-step convention, initializer invariants, eps-loss."""
from __future__ import annotations

import math
from typing import Iterator

import pytest
import torch

from navidiff.models.diffusion import EpsNet, LeapfrogHead, LinearBetaSchedule, _linear_no_bias


pytestmark = pytest.mark.usefixtures("one_thread")


def _head(**kw: object) -> LeapfrogHead:
    torch.manual_seed(0)
    return LeapfrogHead(**{"feat_dim": 8, "cond_dim": 3, "hidden": 32, "candidates": 6, **kw})


def _inputs(b: int = 4, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    return tuple(torch.randn(b, n, generator=g, dtype=dtype) for n in (8, 3, 2))


def test_schedule_values() -> None:
    s = LinearBetaSchedule().double()
    assert s.steps == 100 and s.betas[0].item() == pytest.approx(1e-4) and s.betas[-1].item() == pytest.approx(5e-2)
    assert torch.allclose(s.alphas, 1 - s.betas) and torch.allclose(s.alpha_bars, torch.cumprod(s.alphas, 0))
    assert torch.allclose(s.one_minus_alpha_bars, 1 - s.alpha_bars, rtol=0, atol=1e-15)
    assert round(s.alpha_bars[4].item(), 5) == pytest.approx(0.99447, abs=1e-9)
    assert s.alpha_bars[99].item() == pytest.approx(0.078, abs=1e-3)  # the chain never reaches N(0, I)


def test_iterated_noising_matches_closed_form() -> None:
    s, g, n, x0, t_end = LinearBetaSchedule().double(), torch.Generator().manual_seed(0), 100_000, 0.7, 30
    x = torch.full((n,), x0, dtype=torch.float64)
    for t in range(t_end + 1):  # x_t = sqrt(alpha_t) x_{t-1} + sqrt(beta_t) eps, with x_{-1} = x0
        x = s.alphas[t].sqrt() * x + s.betas[t].sqrt() * torch.randn(n, generator=g, dtype=torch.float64)
    eps = torch.randn(n, generator=g, dtype=torch.float64)
    closed = s.q_sample(torch.full((n,), x0, dtype=torch.float64), t_end, eps)
    abar = s.alpha_bars[t_end].item()
    mean, var = math.sqrt(abar) * x0, 1 - abar  # 0.6212, 0.2124
    se_mean, se_var = math.sqrt(var / n), var * math.sqrt(2 / n)
    for sample in (x, closed):
        assert abs(sample.mean().item() - mean) < 4 * se_mean
        assert abs(sample.var().item() - var) < 4 * se_var
    # q_sample broadcasts a per-row t over the trailing dims
    t = torch.tensor([0, 99])
    out = s.q_sample(torch.ones(2, 3, dtype=torch.float64), t, torch.zeros(2, 3, dtype=torch.float64))
    assert torch.allclose(out, s.alpha_bars[t].sqrt()[:, None].expand(2, 3))


@pytest.mark.parametrize("start", [0, 4, 37, 99])
def test_oracle_eps_reverse_chain_returns_x0(start: int) -> None:
    s, g = LinearBetaSchedule().double(), torch.Generator().manual_seed(start)
    x0 = torch.randn(16, 2, generator=g, dtype=torch.float64)
    x = 3.0 * torch.randn(16, 2, generator=g, dtype=torch.float64)  # any start, not only the marginal
    for t in reversed(range(start + 1)):
        eps = (x - s.alpha_bars[t].sqrt() * x0) / s.one_minus_alpha_bars[t].sqrt()
        x = s.p_sample(x, t, eps)
    assert (x - x0).abs().max().item() < 1e-12


def test_zero_eps_scales_by_inverse_sqrt_alpha() -> None:
    head = _head().double()
    last = head.eps_net.layers[-1]
    with torch.no_grad():  # the last ConcatSquash layer then outputs exactly 0
        for p in (last.layer.weight, last.layer.bias, last.shift.weight):
            p.zero_()
    feat, cond, _ = _inputs(dtype=torch.float64)
    x = torch.randn(4, 6, 2, dtype=torch.float64)
    factor = head.schedule.alphas[: head.leap].prod().rsqrt()
    assert factor.item() == pytest.approx(1.00278, abs=1e-5)  # not the identity: a 0.28 % scale
    assert (head.denoise(x, feat, cond) - factor * x).abs().max().item() < 1e-12
    # the noise term of p_sample is sqrt(beta_t) * noise_scale * z
    z = torch.randn(4, 6, 2, dtype=torch.float64)
    s = head.schedule
    noisy = s.p_sample(x, 3, torch.zeros_like(x), noise=z, noise_scale=0.5)
    assert torch.allclose(noisy, x / s.alphas[3].sqrt() + 0.5 * s.betas[3].sqrt() * z, atol=1e-14)


def test_sigma_to_zero_collapses_candidates_and_c_hat_has_unit_spread() -> None:
    head = _head().double()
    feat, cond, anchor = _inputs(dtype=torch.float64)
    mu, logvar, c_hat = head.initialize(feat, anchor)
    assert torch.allclose(c_hat.std(dim=1).mean(-1), torch.ones(4, dtype=torch.float64), atol=1e-9)
    x_kappa = mu.unsqueeze(1) + math.exp(-200.0 / 2) * c_hat
    out = head.denoise(x_kappa, feat, cond)
    ref = head.denoise(mu.unsqueeze(1), feat, cond)  # the denoised mean, one candidate
    assert (out - ref).abs().max().item() < 1e-12
    assert not torch.allclose(ref.squeeze(1), mu)  # the refinement did move the mean


def test_forward_init_shapes_determinism_and_batch_independence() -> None:
    head = _head()
    feat, cond, anchor = _inputs()
    cand, mu, logvar = head(feat, cond, anchor)
    assert cand.shape == (4, 6, 2) and mu.shape == (4, 2) and logvar.shape == (4, 1)
    assert torch.equal(mu, anchor)  # f_mu's last layer is zero at init
    assert torch.allclose(logvar, torch.full_like(logvar, 2 * math.log(0.5)), atol=0.05)
    assert (cand.abs() < head.loc_bound).all() and (cand.std(dim=1) > 0.1).all()  # distinct candidates
    assert torch.equal(head(feat, cond, anchor)[0], cand)  # noise_scale 0: deterministic
    # rows are computed independently: row 2 alone gives the same candidates
    assert torch.allclose(head(feat[2:3], cond[2:3], anchor[2:3])[0], cand[2:3], atol=1e-6)
    # refinement centred near the anchor: the mean candidate (pre-bound) stays close to it
    assert ((cand.mean(1) - anchor).abs() < 0.5).all()


def test_anchored_flag_and_cond_free_head() -> None:
    feat, cond, anchor = _inputs()
    with pytest.raises(ValueError, match="anchor"):
        _head()(feat, cond, None)
    free = _head(anchored=False, cond_dim=0)
    with pytest.raises(ValueError, match="anchor"):
        free(feat, None, anchor)
    cand, mu, logvar = free(feat, None)
    assert cand.shape == (4, 6, 2) and torch.equal(mu, torch.zeros(4, 2))
    with pytest.raises(ValueError, match="cond"):
        EpsNet(2, 8, 3)(torch.zeros(4, 1, 2), 0, feat, None)


def test_eps_loss_gradients_reach_eps_net_only() -> None:
    head = _head()
    feat, cond, anchor = _inputs(b=16)
    loss = head.eps_loss(anchor, feat, cond, generator=torch.Generator().manual_seed(0))
    assert loss.ndim == 0 and torch.isfinite(loss)
    loss.backward()
    for name, p in head.eps_net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert all(p.grad is None for p in head.f_mu.parameters())
    again = head.eps_loss(anchor, feat, cond, generator=torch.Generator().manual_seed(0))
    assert again.item() == pytest.approx(loss.item())  # the generator fixes t and eps


def test_eps_loss_learns_bimodal_toy() -> None:
    """x0 = (+-1, 0) by the sign of a context feature; 300 Adam steps more than halve the eps-MSE.

    (Measured here: 0.99 -> 0.03; the leap then brings near-mode starts from 0.13 to 0.05.)
    """
    torch.manual_seed(0)
    head = LeapfrogHead(feat_dim=1, cond_dim=0, hidden=64, candidates=4)
    opt = torch.optim.Adam(head.eps_net.parameters(), lr=3e-3)
    g, ge = torch.Generator().manual_seed(0), torch.Generator().manual_seed(1)

    def batch(gen: torch.Generator, n: int = 256) -> tuple[torch.Tensor, torch.Tensor]:
        side = torch.randint(0, 2, (n, 1), generator=gen).float() * 2 - 1
        return torch.cat([side, torch.zeros_like(side)], -1), side

    x_eval, f_eval = batch(ge, 2048)

    def evaluate() -> float:
        with torch.no_grad():
            return head.eps_loss(x_eval, f_eval, None, generator=torch.Generator().manual_seed(2)).item()

    initial = evaluate()
    for _ in range(300):
        x0, feat = batch(g)
        loss = head.eps_loss(x0, feat, None, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    final = evaluate()
    assert initial > 0.7 and final < 0.5 * initial, (initial, final)
    # the kappa-step leap now pulls starts near a mode (noise ~ the t = 4 level) onto that mode
    x0, feat = x_eval[:64], f_eval[:64]
    start = x0.unsqueeze(1) + 0.1 * torch.randn(64, 8, 2, generator=ge)
    with torch.no_grad():
        out = head.denoise(start, feat, None)
    before, after = ((v - x0.unsqueeze(1)).norm(dim=-1).mean().item() for v in (start, out))
    assert after < 0.6 * before, (before, after)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("leap", {"leap": 0}),
        ("leap", {"leap": 101}),
        ("candidates", {"candidates": 1}),
        ("steps", {"steps": 0}),
        ("beta_start", {"beta_start": 0.0}),
        ("beta_end", {"beta_start": 0.1, "beta_end": 0.05}),
        ("hidden", {"hidden": 1}),
        ("time_embed", {"time_embed": 15}),
        ("noise_scale", {"noise_scale": -1.0}),
        ("loc_bound", {"loc_bound": 0.0}),
        ("feat_dim", {"feat_dim": 0}),
        ("init_std", {"init_std": 100.0}),
    ],
)
def test_bad_constructor_values_name_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(ValueError, match=field):
        LeapfrogHead(**{"feat_dim": 8, "cond_dim": 3, **kwargs})


def _random_head_and_inputs(seed: int, requires_grad: bool = False):
    """A float64 head with non-trivial denoiser weights, and feat (5, 16), cond (5, 35), x (5, 6, 2) drawn from ``seed``."""
    torch.manual_seed(0)
    head = LeapfrogHead(16, 35, hidden=32, candidates=6).double()
    with torch.no_grad():
        for prm in head.eps_net.parameters():
            prm.normal_(std=0.3)
    g = torch.Generator().manual_seed(seed)
    inputs = [torch.randn(*s, generator=g, dtype=torch.float64, requires_grad=requires_grad)
              for s in ((5, 16), (5, 35), (5, 6, 2))]
    return head, g, *inputs


def test_prepared_step_equals_the_full_context_forward() -> None:
    """`EpsNet.step` (robot_feat and I_C projected once per pass, the step embedding as a vector) == `forward`."""
    head, _, feat, cond, x = _random_head_and_inputs(1)
    base = head.eps_net.base_context(feat, cond)
    for t in (0, 3, 99):
        torch.testing.assert_close(head.eps_net.step(x, t, base), head.eps_net(x, t, feat, cond), rtol=1e-12, atol=1e-12)


def test_prepared_step_backward_equals_the_full_context_forward() -> None:
    """The denoising pass through `EpsNet.step` (bias folded into the shift, addcmul, the narrow-input product's
    own backward) gives the gradients of the plain `forward` for every parameter and input (float64)."""
    head, g, feat, cond, x = _random_head_and_inputs(2, requires_grad=True)
    weights = torch.randn(5, 6, 2, generator=g, dtype=torch.float64)

    def run(fast: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        head.zero_grad()
        base = head.eps_net.base_context(feat, cond)
        y = x
        for t in reversed(range(head.leap)):
            eps = head.eps_net.step(y, t, base) if fast else head.eps_net(y, t, feat, cond)
            y = head.schedule.p_sample(y, t, eps)
        inputs = [feat, cond, x, *head.eps_net.parameters()]
        return y, list(torch.autograd.grad((y * weights).sum(), inputs))

    (y_fast, g_fast), (y_ref, g_ref) = run(True), run(False)
    torch.testing.assert_close(y_fast, y_ref, rtol=1e-12, atol=1e-12)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    assert all(v.abs().sum() > 0 for v in g_fast)  # every parameter and input takes a gradient


def test_narrow_input_linear_gradients_equal_autograd_of_the_product() -> None:
    g = torch.Generator().manual_seed(4)
    x = torch.randn(7, 3, 2, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(5, 2, generator=g, dtype=torch.float64, requires_grad=True)
    dy = torch.randn(7, 3, 5, generator=g, dtype=torch.float64)
    out = _linear_no_bias(x, w)
    assert "NarrowInputLinear" in type(out.grad_fn.next_functions[0][0]).__name__  # (its output reshaped)
    got = torch.autograd.grad(out, (x, w), dy)
    want = torch.autograd.grad(torch.nn.functional.linear(x, w), (x, w), dy)
    torch.testing.assert_close(out, torch.nn.functional.linear(x, w), rtol=1e-14, atol=1e-14)
    for a, b in zip(got, want):
        torch.testing.assert_close(a, b, rtol=1e-13, atol=1e-13)
    with torch.no_grad():  # inference: the plain product, nothing recorded
        assert _linear_no_bias(x, w).grad_fn is None
