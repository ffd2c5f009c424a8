"""Leapfrog diffusion (LED) head: K candidate pre-tanh actions from ``robot_feat``, ``cond`` and an anchor.

Data space. The diffusion runs in the pre-tanh space ``z`` of the policy: the executed action is
``a = low + (high - low) (tanh(z) + 1) / 2`` (``v_pref * tanh(z)`` for a symmetric box). The anchor
(e.g. the port-Hamiltonian action) reaches `LeapfrogHead` already mapped to z-space by the caller,
and so do the collected actions given to `LeapfrogHead.eps_loss`. The refined candidates are
soft-bounded with ``loc_bound * tanh(c / loc_bound)`` (as `GaussianHead` bounds its location) and
become the component locations of `navidiff.models.mixture.UniformTanhMixture`.

Pipeline (docs/model_design.md section 4.3): an initializer predicts a mean ``mu``, a log-variance
and K raw samples ``C``; ``x_kappa = mu + exp(logvar / 2) C_hat`` with ``C_hat`` normalised to unit
spread; then ``leap`` (kappa) reverse steps t = kappa-1, ..., 0 of a 100-step linear schedule with
the ConcatSquash denoiser `EpsNet`. With ``noise_scale = 0`` the candidates are a deterministic
function of the inputs, so the mixture log-prob on top is exact.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from navidiff.models.heads import make_mlp


def _at(values: Tensor, t: Tensor | int, like: Tensor) -> Tensor:
    """``values[t]`` shaped to broadcast against ``like`` (an int t, or t of shape ``like.shape[:t.ndim]``)."""
    t = torch.as_tensor(t, device=values.device, dtype=torch.long)
    out = values[t].to(like.dtype)
    return out.reshape(*t.shape, *([1] * (like.ndim - t.ndim)))


class LinearBetaSchedule(nn.Module):
    """DDPM schedule with beta linear from ``beta_start`` to ``beta_end`` over ``steps`` steps (0-based t).

    Buffers ``betas``, ``alphas = 1 - betas``, ``alpha_bars = cumprod(alphas)`` and
    ``one_minus_alpha_bars``, all (steps,) float64.
    With LED's values (100 steps, 1e-4 -> 5e-2) ``alpha_bars[99]`` is about 0.078, so the chain never
    reaches N(0, I); the leap starts from the initializer's samples instead.
    """

    def __init__(self, steps: int = 100, beta_start: float = 1e-4, beta_end: float = 5e-2) -> None:
        super().__init__()
        if int(steps) != steps or steps < 1:
            raise ValueError(f"diffusion.steps={steps!r}: must be an integer >= 1")
        if not 0.0 < beta_start <= beta_end < 1.0:
            raise ValueError(f"diffusion.beta_start={beta_start}, beta_end={beta_end}: "
                             "need 0 < beta_start <= beta_end < 1")
        betas = torch.linspace(beta_start, beta_end, int(steps), dtype=torch.float64)
        log_abar = torch.cumsum(torch.log1p(-betas), 0)
        # float64, cast at use; 1 - abar via expm1, since 1 - (1 - 1e-4) loses 4 digits to cancellation
        self.register_buffer("betas", betas)
        self.register_buffer("alphas", 1.0 - betas)
        self.register_buffer("alpha_bars", log_abar.exp())
        self.register_buffer("one_minus_alpha_bars", -torch.expm1(log_abar))

    @property
    def steps(self) -> int:
        return self.betas.numel()

    def q_sample(self, x0: Tensor, t: Tensor | int, eps: Tensor) -> Tensor:
        """Closed-form forward marginal ``sqrt(abar_t) x0 + sqrt(1 - abar_t) eps``; t int or (B,) long."""
        abar, rest = _at(self.alpha_bars, t, x0), _at(self.one_minus_alpha_bars, t, x0)
        return abar.sqrt() * x0 + rest.sqrt() * eps

    def p_sample(
        self, x_t: Tensor, t: Tensor | int, eps_hat: Tensor, noise: Tensor | None = None, noise_scale: float = 0.0
    ) -> Tensor:
        """One reverse step x_t -> x_{t-1} (0-based t, step t uses beta_t and abar_t including step t).

        ``x_{t-1} = (x_t - beta_t / sqrt(1 - abar_t) eps_hat) / sqrt(alpha_t) + noise_scale sqrt(beta_t) z``.
        This is the convention of LED's code, not the paper's off-by-one (which uses alpha_{t-1} and
        divides by zero at the first step); with an exact eps for a point mass the step t = 0 returns
        x0. ``noise`` defaults to a standard normal draw when ``noise_scale > 0``.
        """
        beta, rest, alpha = (_at(v, t, x_t) for v in (self.betas, self.one_minus_alpha_bars, self.alphas))
        x = (x_t - beta / rest.sqrt() * eps_hat) / alpha.sqrt()
        if noise_scale > 0.0:
            noise = torch.randn_like(x_t) if noise is None else noise
            x = x + noise_scale * beta.sqrt() * noise
        return x


def time_embedding(t: Tensor, dim: int) -> Tensor:
    """Sinusoidal embedding of integer steps: t (*b,) -> (*b, dim) float64, [sin(t w_i), cos(t w_i)]."""
    half = dim // 2
    freqs = torch.exp(-math.log(10_000.0) * torch.arange(half, device=t.device, dtype=torch.float64) / half)
    angles = t.to(torch.float64).unsqueeze(-1) * freqs
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class _NarrowInputLinear(torch.autograd.Function):
    """``x @ w^T`` for an input of a few features (x (N, i), w (o, i), i = the action's 2 dims) whose backward forms
    its two products as 2-row results, ``w^T dy^T`` and ``x^T dy``, instead of autograd's 2-column ``dy w`` and
    ``dy^T x``: the same sums, which the CPU BLAS runs 3-10x faster in this shape (docs/training.md § Speed)."""

    @staticmethod
    def forward(ctx, x: Tensor, w: Tensor) -> Tensor:
        ctx.save_for_backward(x, w)
        return x @ w.t()

    @staticmethod
    def backward(ctx, dy: Tensor) -> tuple[Tensor | None, Tensor | None]:
        x, w = ctx.saved_tensors
        dx = (w.t() @ dy.t()).t() if ctx.needs_input_grad[0] else None
        dw = (x.t() @ dy).t() if ctx.needs_input_grad[1] else None
        return dx, dw


def _linear_no_bias(x: Tensor, weight: Tensor) -> Tensor:
    """``x @ weight^T`` over the last dim of x (*b, i); inputs of at most 4 features take `_NarrowInputLinear`
    where autograd records (the plain product otherwise: inference, export)."""
    if weight.shape[1] > 4 or not torch.is_grad_enabled() or not (x.requires_grad or weight.requires_grad):
        return F.linear(x, weight)
    return _NarrowInputLinear.apply(x.reshape(-1, x.shape[-1]), weight).unflatten(0, x.shape[:-1])


class ConcatSquashLinear(nn.Module):
    """``Linear(x) * sigmoid(W_g ctx) + W_b ctx``: x (*b, K, i), ctx (*b, 1, c) -> (*b, K, o)."""

    def __init__(self, in_dim: int, out_dim: int, ctx_dim: int, gain: float = 1.0) -> None:
        super().__init__()
        self.layer = nn.Linear(in_dim, out_dim)
        self.gate = nn.Linear(ctx_dim, out_dim)
        self.shift = nn.Linear(ctx_dim, out_dim, bias=False)
        for lin in (self.layer, self.shift):
            nn.init.orthogonal_(lin.weight, gain=gain)
        nn.init.zeros_(self.layer.bias)

    def forward(self, x: Tensor, ctx: Tensor) -> Tensor:
        return self.layer(x) * torch.sigmoid(self.gate(ctx)) + self.shift(ctx)

    def split_context(self, base: Tensor, step: Tensor) -> tuple[Tensor, Tensor]:
        """gate and shift pre-activations of ``ctx = [base, step]`` as two products: base (*b, 1, c0) once per
        denoising pass, step (c - c0,) (the step embedding, one per step) as a vector -> (*b, 1, o) each."""
        c0 = base.shape[-1]
        w_g, w_s = self.gate.weight, self.shift.weight
        gate = F.linear(base, w_g[:, :c0], self.gate.bias) + F.linear(step, w_g[:, c0:])
        return gate, F.linear(base, w_s[:, :c0]) + F.linear(step, w_s[:, c0:])


class EpsNet(nn.Module):
    """ConcatSquash noise predictor: x (B, K, A), t (int or (B,)), robot_feat (B, d), cond (B, c) -> eps (B, K, A).

    Widths A -> hidden -> hidden -> hidden/2 -> A; every layer is squashed by the context
    ``[robot_feat, cond_embedding, sin/cos(t)]``, shared by (broadcast over) the K candidates.
    A sinusoidal embedding of t replaces LED's ``[beta, sin beta, cos beta]`` (cos beta ~ 1 for all t).
    The last layer starts small, so the untrained refinement is close to the identity.
    """

    def __init__(
        self, action_dim: int, feat_dim: int, cond_dim: int, hidden: int = 256, time_embed: int = 16,
        cond_embed: int = 32,
    ) -> None:
        super().__init__()
        self.time_embed, self.cond_dim = int(time_embed), int(cond_dim)
        self.cond_net = nn.Sequential(nn.Linear(cond_dim, cond_embed), nn.SiLU()) if cond_dim > 0 else None
        ctx_dim = feat_dim + (cond_embed if cond_dim > 0 else 0) + self.time_embed
        dims = [action_dim, hidden, hidden, hidden // 2, action_dim]
        self.layers = nn.ModuleList(
            ConcatSquashLinear(i, o, ctx_dim, gain=0.01 if k == len(dims) - 2 else 1.0)
            for k, (i, o) in enumerate(zip(dims[:-1], dims[1:]))
        )

    def context(self, t: Tensor | int, robot_feat: Tensor, cond: Tensor | None) -> Tensor:
        """(B, 1, ctx_dim) context of step t."""
        t = torch.as_tensor(t, device=robot_feat.device).expand(robot_feat.shape[:-1])
        parts = [robot_feat]
        if self.cond_net is not None:
            if cond is None:
                raise ValueError(f"EpsNet built with cond_dim={self.cond_dim} needs a cond tensor")
            parts.append(self.cond_net(cond))
        parts.append(time_embedding(t, self.time_embed).to(robot_feat.dtype))
        return torch.cat(parts, dim=-1).unsqueeze(-2)

    def forward(self, x: Tensor, t: Tensor | int, robot_feat: Tensor, cond: Tensor | None) -> Tensor:
        ctx = self.context(t, robot_feat, cond)
        for k, layer in enumerate(self.layers):
            x = layer(x, ctx)
            if k < len(self.layers) - 1:
                x = F.silu(x)
        return x

    def base_context(self, robot_feat: Tensor, cond: Tensor | None) -> Tensor:
        """The step-independent part ``[robot_feat, cond_embedding]`` (B, 1, c0) of `context`."""
        return self.context(0, robot_feat, cond)[..., : -self.time_embed]

    def step(self, x: Tensor, t: int, base: Tensor) -> Tensor:
        """`forward` at an integer step t shared by the batch, from `base_context` (computed once per
        denoising pass; the step embedding enters each layer as one vector product): the same numbers to
        float rounding. Each layer's bias goes into its (B, 1, o) shift, ``(x W^T + b) g + s = x W^T g + (b g + s)``,
        so the (B, K, o) activations take one product and one fused multiply-add (``addcmul``) instead of
        a bias copy, a product and a sum."""
        emb = time_embedding(torch.tensor(t, device=x.device), self.time_embed).to(x.dtype)
        for k, layer in enumerate(self.layers):
            gate, shift = layer.split_context(base, emb)
            gate = torch.sigmoid(gate)
            x = torch.addcmul(torch.addcmul(shift, gate, layer.layer.bias), _linear_no_bias(x, layer.layer.weight), gate)
            if k < len(self.layers) - 1:
                x = F.silu(x)
        return x


class LeapfrogHead(nn.Module):
    """LED head: robot_feat (B, d), cond (B, c), anchor (B, A) or None -> cand (B, K, A), mu (B, A), logvar (B, 1).

    All tensors are in the pre-tanh space z (see the module docstring). Initializer:
    ``mu = anchor + f_mu([anchor, robot_feat])`` (``[anchor, robot_feat, cond]`` with ``init_cond``:
    the initializer reads I_C too) with the last layer of f_mu zero, so mu starts
    exactly at the anchor (``anchored=False``: ``mu = f_mu(robot_feat)``, anchor must be None);
    ``logvar = f_sigma(.)`` softly bounded to ``[min_logvar, max_logvar]`` (``init_std`` at init);
    ``C = f_C([., scale_enc(logvar)])`` (B, K, A), ``C_hat = C / mean_dims(std_K(C))`` (LED);
    ``x_kappa = mu + exp(logvar / 2) C_hat``. Then ``leap`` reverse steps t = leap-1, ..., 0 with
    `EpsNet` (noise ``noise_scale``, 0 = deterministic) and ``cand = loc_bound tanh(x_0 / loc_bound)``.
    """

    def __init__(
        self,
        feat_dim: int,
        cond_dim: int,
        action_dim: int = 2,
        candidates: int = 20,
        steps: int = 100,
        beta_start: float = 1e-4,
        beta_end: float = 5e-2,
        leap: int = 5,
        hidden: int = 256,
        time_embed: int = 16,
        noise_scale: float = 0.0,
        loc_bound: float = 3.0,
        anchored: bool = True,
        init_std: float = 0.5,
        min_logvar: float = -12.0,
        max_logvar: float = 2.0,
        init_cond: bool = False,
    ) -> None:
        super().__init__()
        if not isinstance(init_cond, bool):
            raise ValueError(f"diffusion.init_cond={init_cond!r}: must be true or false")
        ints = {"feat_dim": (feat_dim, 1), "cond_dim": (cond_dim, 0), "action_dim": (action_dim, 1),
                "candidates": (candidates, 2), "steps": (steps, 1), "hidden": (hidden, 2),
                "time_embed": (time_embed, 2)}
        for name, (value, least) in ints.items():
            if isinstance(value, bool) or int(value) != value or value < least:
                raise ValueError(f"diffusion.{name}={value!r}: must be an integer >= {least}")
        if time_embed % 2:
            raise ValueError(f"diffusion.time_embed={time_embed}: must be even (sin and cos halves)")
        if isinstance(leap, bool) or int(leap) != leap or not 1 <= leap <= steps:
            raise ValueError(f"diffusion.leap={leap!r}: must be an integer in [1, steps={steps}]")
        if not noise_scale >= 0.0:
            raise ValueError(f"diffusion.noise_scale={noise_scale}: must be >= 0")
        if not loc_bound > 0.0:
            raise ValueError(f"diffusion.loc_bound={loc_bound}: must be > 0")
        if not (init_std > 0.0 and min_logvar < 2.0 * math.log(init_std) < max_logvar):
            raise ValueError(f"diffusion.init_std={init_std}: need min_logvar={min_logvar} < 2 log(init_std) "
                             f"< max_logvar={max_logvar}")
        self.action_dim, self.candidates, self.leap = int(action_dim), int(candidates), int(leap)
        self.noise_scale, self.loc_bound, self.anchored = float(noise_scale), float(loc_bound), bool(anchored)
        self.min_logvar, self.max_logvar = float(min_logvar), float(max_logvar)
        frac = (2.0 * math.log(init_std) - min_logvar) / (max_logvar - min_logvar)
        self.logvar_bias = math.log(frac / (1.0 - frac))  # sigmoid(raw + bias) = frac at raw = 0

        self.init_cond = init_cond and cond_dim > 0
        in_dim = feat_dim + (action_dim if self.anchored else 0) + (cond_dim if self.init_cond else 0)
        widths = (hidden, hidden // 2)
        self.f_mu = make_mlp(in_dim, widths, action_dim, "silu", out_gain=0.0)
        self.f_sigma = make_mlp(in_dim, widths, 1, "silu", out_gain=0.01)
        self.scale_enc = nn.Sequential(nn.Linear(1, 16), nn.SiLU(), nn.Linear(16, 32), nn.SiLU())
        self.f_c = make_mlp(in_dim + 32, (hidden, hidden), candidates * action_dim, "silu", out_gain=1.0)
        self.schedule = LinearBetaSchedule(steps, beta_start, beta_end)
        self.eps_net = EpsNet(action_dim, feat_dim, cond_dim, hidden, time_embed)

    def _inputs(self, robot_feat: Tensor, anchor: Tensor | None, cond: Tensor | None) -> Tensor:
        if self.anchored and anchor is None:
            raise ValueError("LeapfrogHead(anchored=True) needs an anchor (B, A) in z-space, got None")
        if not self.anchored and anchor is not None:
            raise ValueError("LeapfrogHead(anchored=False) takes no anchor: pass anchor=None or build it anchored")
        if self.init_cond and cond is None:
            raise ValueError("LeapfrogHead(init_cond=True) needs cond (B, c) for its initializer, got None")
        parts = ([anchor] if self.anchored else []) + [robot_feat] + ([cond] if self.init_cond else [])
        return torch.cat(parts, dim=-1) if len(parts) > 1 else robot_feat

    @staticmethod
    def normalize(c: Tensor) -> Tensor:
        """C (B, K, A) -> C / mean_A(std_K(C)): unit mean spread over the candidates."""
        return c / (c.std(dim=-2, keepdim=True).mean(dim=-1, keepdim=True) + 1e-12)

    def initialize(
        self, robot_feat: Tensor, anchor: Tensor | None = None, cond: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Initializer: -> mu (B, A), logvar (B, 1), C_hat (B, K, A) (``cond`` read with ``init_cond`` only)."""
        h = self._inputs(robot_feat, anchor, cond)
        mu = self.f_mu(h) + (anchor if self.anchored else 0.0)
        span = self.max_logvar - self.min_logvar
        logvar = self.min_logvar + span * torch.sigmoid(self.f_sigma(h) + self.logvar_bias)
        c = self.f_c(torch.cat([h, self.scale_enc(logvar)], dim=-1))
        return mu, logvar, self.normalize(c.unflatten(-1, (self.candidates, self.action_dim)))

    def denoise(self, x: Tensor, robot_feat: Tensor, cond: Tensor | None) -> Tensor:
        """``leap`` reverse steps t = leap-1, ..., 0 from x_kappa (B, K, A) -> x_0 (B, K, A)."""
        base = self.eps_net.base_context(robot_feat, cond)  # robot_feat and I_C enter once, not once a step
        for t in reversed(range(self.leap)):
            eps_hat = self.eps_net.step(x, t, base)
            x = self.schedule.p_sample(x, t, eps_hat, noise_scale=self.noise_scale)
        return x

    def forward(
        self, robot_feat: Tensor, cond: Tensor | None, anchor: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """-> cand (B, K, A) bounded pre-tanh candidates, mu (B, A), logvar (B, 1)."""
        mu, logvar, c_hat = self.initialize(robot_feat, anchor, cond)
        x_kappa = mu.unsqueeze(-2) + torch.exp(0.5 * logvar).unsqueeze(-2) * c_hat
        x0 = self.denoise(x_kappa, robot_feat, cond)
        return self.loc_bound * torch.tanh(x0 / self.loc_bound), mu, logvar

    def eps_loss(
        self, x0: Tensor, robot_feat: Tensor, cond: Tensor | None, generator: torch.Generator | None = None
    ) -> Tensor:
        """Epsilon-MSE (LED's antithetic t, halves t and steps-1-t) on x0 (B, A) in z-space -> scalar.

        The Diffusion-QL / DIPO behaviour-cloning regulariser: x0 are the collected actions mapped to z
        by the caller (detach them there if the policy should not be trained through them).
        """
        b, steps = x0.shape[0], self.schedule.steps
        half = torch.randint(0, steps, ((b + 1) // 2,), generator=generator, device=x0.device)
        t = torch.cat([half, steps - 1 - half])[:b]
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        x_t = self.schedule.q_sample(x0, t, eps)
        eps_hat = self.eps_net(x_t.unsqueeze(-2), t, robot_feat, cond).squeeze(-2)
        return F.mse_loss(eps_hat, eps)
