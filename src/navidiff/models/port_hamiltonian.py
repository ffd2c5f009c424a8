"""Port-Hamiltonian layer: crowd state + encoder features -> IDA-PBC robot command (model_design.md 3.5).

Every agent i (row 0 = robot) has a state x_i = (q_i, p_i) in R^4, interleaved as 4i + [qx, qy, px, py];
unit mass, so p is a velocity. The learned closed loop is x' = (J - R) dH/dx with

* R = (diag(d) + L(s)) kron diag(0, 0, lambda_p, lambda_p): PSD, damps momenta only;
* J = I_M kron J_can + A kron diag(0, 0, 1, 1): skew, with pairwise exchange on the momentum rows;
* H = E + U_goal + U_soc + U_res: an explicit function of x, conditioned on a context (encoder features,
  pair features built from the input positions) that is held fixed when differentiating w.r.t. x.

Because J and R couple agents through the p-rows only and the robot keeps its physical mass, the robot's
q-rows of the closed loop equal p_0 and the IDA-PBC matching is exact. Passivity holds for this modelled
closed loop only; real humans follow ORCA / social force, so it is no stability guarantee in the env.

Two paths give the same action, force and energy (to float rounding; tests/test_port_hamiltonian.py):

* ``fast`` (the default when not ``debug``): the command needs only the robot's row of (J - R) dH/dx,
  so only the 2M pair features (0, j) and (j, 0) are built (not M^2) and dH/dx is written in closed
  form (`robot_row_context`, `closed_form_grad`). No autograd at run time: it runs under
  ``torch.inference_mode()`` and can be captured by ``torch.export``.
* the reference (``fast=False`` or ``debug``): the full context (every pair) and dH/dx by autograd,
  also when called under ``torch.no_grad()`` (it re-enables grad internally and only builds a
  second-order graph when the caller is in grad mode); it cannot run under ``torch.inference_mode()``.
  ``closed_loop`` and ``matrices`` (every agent's flow, dense R and J) use it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from navidiff.models.heads import inv_softplus, make_mlp

_EPS = 1e-9  # inside smooth norms: finite gradients for coincident (or zeroed padded) agents
_CLIP_EPS = 1e-12


def smooth_norm(v: Tensor, eps: float = _EPS) -> Tensor:
    """sqrt(|v|^2 + eps) over the last dim: differentiable at v = 0."""
    return torch.sqrt(v.pow(2).sum(-1) + eps)


def clip_norm(a: Tensor, limit: Tensor) -> Tensor:
    """a (B, 2) scaled down to norm ``limit`` (B,) where longer; identity (and smooth) elsewhere."""
    scale = torch.clamp(limit / smooth_norm(a, _CLIP_EPS), max=1.0)
    return a * scale.unsqueeze(-1)


def kron_blocks(a: Tensor, b: Tensor) -> Tensor:
    """Batched Kronecker product: a (B, M, M), b (k, k) -> (B, kM, kM), entry [ki + r, kj + c] = a_ij b_rc."""
    bsz, m, k = a.shape[0], a.shape[-1], b.shape[-1]
    return (a[:, :, None, :, None] * b[None, None, :, None, :]).reshape(bsz, k * m, k * m)


class PHContext(NamedTuple):
    """Everything H, R and J need besides x: per-sample tensors, held fixed w.r.t. x (not w.r.t. theta)."""

    mask: Tensor  # (B, M) bool, robot row True
    s: Tensor  # (B, M, M) pair damping weights: symmetric, >= 0, zero diagonal and padded rows/cols
    d: Tensor  # (B, M) self damping >= 0, zero on padded agents
    A: Tensor  # (B, M, M) skew momentum coupling, zero on padded rows/cols
    lambda_p: Tensor  # () momentum damping scale softplus(theta)
    mu: Tensor  # (B, M) kinetic weights: mu_0 = 1 (physical robot mass), zero on padded agents
    k_g: Tensor  # (B,) goal stiffness
    w: Tensor  # (B, M) social weights robot -> n; w_0 = 0 and zero on padded agents
    rho: Tensor  # (B, M) radii (padded -> 0)
    delta: Tensor  # (B,) preferred social distance
    goal: Tensor  # (B, 2)
    h0: Tensor  # (B, d) robot feature, input of U_res
    side_w: Tensor | None = None  # (B, M) passing-side weights k_side |sigma| gate_n >= 0 (None: no U_side)
    side_dir: Tensor | None = None  # (B, 2) unit heading of the side term (input velocity, else goal direction)
    sigma: Tensor | None = None  # (B,) requested passing side: +1 right (humans on the left), -1 left, 0 none


class RobotRow(NamedTuple):
    """The robot's row of the pair terms (fast path): s_0j (B, M) and A_0j (B, M), zero at j = 0 and padded j."""

    s: Tensor
    A: Tensor


def silu_grad(a: Tensor) -> Tensor:
    """d silu(a) / da = sigmoid(a) (1 + a (1 - sigmoid(a)))."""
    sig = torch.sigmoid(a)
    return sig * (1.0 + a * (1.0 - sig))


def mlp_input_grad(mlp: nn.Sequential, x: Tensor) -> tuple[Tensor, Tensor]:
    """A `make_mlp` ``silu`` MLP with one output: x (B, i) -> (y (B, 1), dy/dx (B, i)) by hand-written backprop.

    Differentiable w.r.t. the weights (the second-order terms the autograd path builds with create_graph).
    """
    linears = [m for m in mlp if isinstance(m, nn.Linear)]
    if any(not isinstance(m, (nn.Linear, nn.SiLU)) for m in mlp) or linears[-1].out_features != 1:
        raise TypeError("mlp_input_grad: needs Linear / SiLU layers and one output")
    pre: list[Tensor] = []
    h = x
    for layer in linears[:-1]:
        a = layer(h)
        pre.append(a)
        h = F.silu(a)
    y = linears[-1](h)
    g = linears[-1].weight.expand(x.shape[0], -1)  # dy/dh_last (B, hidden)
    for layer, a in zip(reversed(linears[:-1]), reversed(pre)):
        g = (g * silu_grad(a)) @ layer.weight
    return y, g


class PortHamiltonianLayer(nn.Module):
    """(q, p (B, M, 2), radius, mask (B, M), feat (B, M, d), goal (B, 2), v_max, social_distance (B,))
    -> {"action": (B, 2), "force": (B, 2), "energy": (B,)} (+ "R", "J": (B, 4M, 4M), "grad_H": (B, M, 4)
    when ``debug``).

    ``force`` u = [(J - R) dH/dx]_{robot p-rows} + r0 p_0 (IDA-PBC with G = [0; I2] on a double integrator
    with drag r0), ``action`` = clip_norm(p_0 + time_step u, v_max), ``energy`` = H(x).
    Padded slots (mask False) may hold any values, NaN included: they are replaced before any use.

    Initialisation (last layers of f_J, f_w and U_res are zero, the per-agent heads have output gain 0.01,
    so the values below hold up to about 1 %): lambda_p = 1, self damping d_i = 1 / time_step (4 /s),
    k_g = 1.25 m/s / time_step (5 m/s^2), pair damping s_ij = 0.02, human kinetic weights mu_n = 1,
    social weights w = 0.2 force_scale (2 m/s^2), U_res constant. Far from the goal the goal force is
    ~k_g, and damping 1 / time_step makes one step dead-beat: p_0 + T (k_g e - p_0 / T) = 1.25 m/s e for any
    current velocity, so after the clip an idle robot and one already at v_max (<= 1.25 m/s) both command
    v_max towards the goal.
    """

    INIT_SPEED = 1.25  # m/s reached in one step far from the goal at init (>= CrowdNav v_pref = 1)
    INIT_PAIR_DAMPING = 0.02
    INIT_SOCIAL_WEIGHT = 0.2  # fraction of force_scale

    def __init__(
        self,
        feat_dim: int,
        hidden: int = 64,
        time_step: float = 0.25,
        barrier_length: float = 0.3,
        force_scale: float = 10.0,
        r0: float = 0.0,
        debug: bool = False,
        fast: bool = True,
        side_force: float = 0.0,
        side_length: float = 0.3,
        side_radius: float = 3.0,
    ) -> None:
        super().__init__()
        for name, value in (("feat_dim", feat_dim), ("hidden", hidden)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ValueError(f"PortHamiltonianLayer.{name}={value!r}: must be a positive integer")
        positive = {"time_step": time_step, "barrier_length": barrier_length, "force_scale": force_scale}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PortHamiltonianLayer.{name}={value!r}: must be a finite number > 0")
        if not (math.isfinite(r0) and r0 >= 0):
            raise ValueError(f"PortHamiltonianLayer.r0={r0!r}: must be a finite number >= 0 (open-loop drag)")
        if not (math.isfinite(side_force) and side_force >= 0):
            raise ValueError(f"PortHamiltonianLayer.side_force={side_force!r}: must be a finite number >= 0 (m/s^2; "
                             "0 = no passing-side potential)")
        for name, value in (("side_length", side_length), ("side_radius", side_radius)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"PortHamiltonianLayer.{name}={value!r}: must be a finite number > 0 (m)")
        self.side_force, self.side_length, self.side_radius = float(side_force), float(side_length), float(side_radius)
        self.feat_dim, self.hidden = int(feat_dim), int(hidden)
        self.time_step, self.barrier_length = float(time_step), float(barrier_length)
        self.force_scale, self.r0, self.debug = float(force_scale), float(r0), bool(debug)
        self.fast = bool(fast)  # robot-row context + closed-form dH/dx (debug always takes the reference path)
        fd, hd = self.feat_dim, self.hidden
        self.pair_net = make_mlp(2 * fd + 3, [hd], hd, "silu", out_gain=1.0)  # F_ij
        self.f_R = make_mlp(hd, [hd, hd], 1, "silu", out_gain=0.01)  # s_ij from F_ij + F_ji
        self.f_J = make_mlp(hd, [hd, hd], 1, "silu", out_gain=0.0)  # g(F_ij), A = g - g^T
        self.f_w = make_mlp(hd, [hd, hd], 1, "silu", out_gain=0.0)  # social weight from F_0n
        self.agent_head = make_mlp(fd, [hd], 3, "silu", out_gain=0.01)  # h_i -> raw [d_i, mu_i, k_g]
        self.res_net = make_mlp(fd + 2, [hd, hd], 1, "silu", out_gain=0.0)  # U_res([h_0, q_0 - g])
        self.theta = nn.Parameter(torch.tensor(inv_softplus(1.0)))
        k_g0 = self.INIT_SPEED / self.time_step
        with torch.no_grad():
            self.f_R[-1].bias.fill_(inv_softplus(self.INIT_PAIR_DAMPING))
            self.f_w[-1].bias.fill_(inv_softplus(self.INIT_SOCIAL_WEIGHT))
            biases = [inv_softplus(1.0 / self.time_step), inv_softplus(1.0), inv_softplus(k_g0 / self.force_scale)]
            self.agent_head[-1].bias.copy_(torch.tensor(biases))
        j_can = torch.tensor([[0.0, 0, 1, 0], [0, 0, 0, 1], [-1, 0, 0, 0], [0, -1, 0, 0]])
        self.register_buffer("_j_can", j_can, persistent=False)
        self.register_buffer("_p_p", torch.diag(torch.tensor([0.0, 0, 1, 1])), persistent=False)

    @property
    def lambda_p(self) -> Tensor:
        """Momentum damping scale softplus(theta) >= 0."""
        return F.softplus(self.theta)

    def context(
        self, q: Tensor, radius: Tensor, mask: Tensor, feat: Tensor, goal: Tensor, social_distance: Tensor
    ) -> PHContext:
        """x-independent pieces (B, ...) of H, R and J from the input positions, features and goal.

        Pair features F_ij = pair_net([h_i, h_j, q_j - q_i, |q_j - q_i|]) use these positions as
        conditioning; `hamiltonian` never differentiates through them.
        """
        mask, q, h, rho, is_robot = self._valid_inputs(q, radius, mask, feat)
        m = mask.shape[1]
        eye = torch.eye(m, dtype=torch.bool, device=q.device)
        pair_mask = (mask.unsqueeze(-1) & mask.unsqueeze(-2) & ~eye).to(q.dtype)  # (B, M, M)
        dq = q.unsqueeze(-3) - q.unsqueeze(-2)  # [b, i, j] = q_j - q_i
        h_i, h_j = h.unsqueeze(2).expand(-1, -1, m, -1), h.unsqueeze(1).expand(-1, m, -1, -1)
        pair_in = torch.cat([h_i, h_j, dq, smooth_norm(dq).unsqueeze(-1)], dim=-1)
        feats = self.pair_net(pair_in)  # (B, M, M, hidden)
        s = F.softplus(self.f_R(feats + feats.transpose(1, 2)).squeeze(-1)) * pair_mask
        s = 0.5 * (s + s.transpose(1, 2))  # exact symmetry whatever the matmul blocking
        g = self.f_J(feats).squeeze(-1)
        a = (g - g.transpose(1, 2)) * pair_mask
        w = self.force_scale * F.softplus(self.f_w(feats[:, 0]).squeeze(-1)) * pair_mask[:, 0]
        d, mu, k_g = self._agent_terms(h, mask, is_robot)
        return PHContext(mask, s, d, a, self.lambda_p, mu, k_g, w, rho, social_distance, goal, h[:, 0])

    @staticmethod
    def _valid_inputs(q: Tensor, radius: Tensor, mask: Tensor, feat: Tensor) -> tuple[Tensor, ...]:
        """mask with the robot row set, q, features and radii with padded rows zeroed, the robot-row indicator."""
        mask = mask.bool().clone()
        mask[:, 0] = True
        keep = mask.unsqueeze(-1)
        is_robot = torch.zeros_like(mask)
        is_robot[:, 0] = True
        return (mask, torch.where(keep, q, torch.zeros_like(q)), torch.where(keep, feat, torch.zeros_like(feat)),
                torch.where(mask, radius, torch.zeros_like(radius)), is_robot)

    def _agent_terms(self, h: Tensor, mask: Tensor, is_robot: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Per-agent heads: self damping d (B, M), kinetic weights mu (B, M; mu_0 = 1), goal stiffness k_g (B,)."""
        raw = self.agent_head(h)  # (B, M, 3)
        maskf = mask.to(h.dtype)
        d = F.softplus(raw[..., 0]) * maskf
        mu = torch.where(is_robot, torch.ones_like(maskf), F.softplus(raw[..., 1])) * maskf
        return d, mu, self.force_scale * F.softplus(raw[:, 0, 2])

    def hamiltonian(self, q: Tensor, p: Tensor, ctx: PHContext) -> Tensor:
        """q, p (B, M, 2) -> H (B,), with the context fixed; padded agents' q, p are ignored."""
        keep = ctx.mask.unsqueeze(-1)
        q = torch.where(keep, q, torch.zeros_like(q))
        p = torch.where(keep, p, torch.zeros_like(p))
        kinetic = 0.5 * (ctx.mu * p.pow(2).sum(-1)).sum(-1)
        e_goal = q[:, 0] - ctx.goal
        u_goal = ctx.k_g * (torch.sqrt(e_goal.pow(2).sum(-1) + 1.0) - 1.0)
        ell = self.barrier_length
        gap = smooth_norm(q - q[:, :1]) - ctx.rho[:, :1] - ctx.rho - ctx.delta.unsqueeze(-1)
        u_soc = (ctx.w * ell * F.softplus(-gap / ell)).sum(-1)
        u_res = F.softplus(self.res_net(torch.cat([ctx.h0, e_goal], dim=-1)).squeeze(-1))
        energy = kinetic + u_goal + u_soc + u_res
        if ctx.side_w is not None:
            lateral = _cross(ctx.side_dir.unsqueeze(1), q - q[:, :1])  # (B, M): > 0 = agent on the left
            ell_s = self.side_length
            energy = energy + (ctx.side_w * ell_s * F.softplus(-ctx.sigma.unsqueeze(-1) * lateral / ell_s)).sum(-1)
        return energy

    def energy_and_grad(self, q: Tensor, p: Tensor, ctx: PHContext) -> tuple[Tensor, Tensor]:
        """q, p (B, M, 2) -> H (B,), dH/dx (B, M, 4) ordered [dq, dp], context fixed.

        The gradient is taken w.r.t. a fresh node x = [q, p]: autograd.grad then follows only the explicit
        paths through x, never those through the context, yet (unlike a detached copy) keeps x connected
        to the caller's q, p, so the action stays differentiable w.r.t. its inputs. The second-order graph
        (theta gets gradients through dH/dx) is built only when the caller is in grad mode.
        """
        if torch.is_inference_mode_enabled():
            raise RuntimeError(
                "PortHamiltonianLayer needs autograd to compute dH/dx and cannot run under "
                "torch.inference_mode(); use torch.no_grad() instead"
            )
        outer = torch.is_grad_enabled()
        with torch.enable_grad():
            x = torch.cat([q, p], dim=-1)
            if not x.requires_grad:
                x.requires_grad_()
            energy = self.hamiltonian(x[..., :2], x[..., 2:], ctx)
            (grad,) = torch.autograd.grad(energy.sum(), x, create_graph=outer)
        return (energy if outer else energy.detach()), grad

    def flow(self, grad_h: Tensor, ctx: PHContext) -> Tensor:
        """dH/dx (B, M, 4) -> (J - R) dH/dx (B, M, 4), without building the 4M x 4M matrices."""
        g_q, g_p = grad_h[..., :2], grad_h[..., 2:]
        damped = (ctx.d + ctx.s.sum(-1)).unsqueeze(-1) * g_p - ctx.s @ g_p  # (diag(d) + L(s)) dH/dp
        p_rows = -g_q + ctx.A @ g_p - ctx.lambda_p * damped
        return torch.cat([g_p, p_rows], dim=-1)

    def closed_loop(self, q: Tensor, p: Tensor, ctx: PHContext) -> Tensor:
        """q, p (B, M, 2) -> x' = (J - R) dH/dx (B, M, 4) for every agent, context fixed."""
        return self.flow(self.energy_and_grad(q, p, ctx)[1], ctx)

    def matrices(self, ctx: PHContext) -> tuple[Tensor, Tensor]:
        """Dense R, J (B, 4M, 4M) in the interleaved per-agent order (tests and logging only)."""
        lam = torch.diag(torch.stack([torch.zeros_like(ctx.lambda_p)] * 2 + [ctx.lambda_p] * 2))
        laplacian = torch.diag_embed(ctx.d + ctx.s.sum(-1)) - ctx.s
        eye = torch.eye(ctx.s.shape[-1], dtype=ctx.s.dtype, device=ctx.s.device).expand_as(ctx.s)
        j_can, p_p = self._j_can.to(ctx.s.dtype), self._p_p.to(ctx.s.dtype)
        return kron_blocks(laplacian, lam), kron_blocks(eye, j_can) + kron_blocks(ctx.A, p_p)

    def robot_row_context(
        self, q: Tensor, radius: Tensor, mask: Tensor, feat: Tensor, goal: Tensor, social_distance: Tensor
    ) -> tuple[PHContext, RobotRow]:
        """`context` restricted to what the robot's command needs: per-agent terms for every agent, pair
        terms for the pairs (0, j) and (j, 0) only (2M pair features instead of M^2).

        The returned PHContext has ``s`` and ``A`` set to None (the full matrices are never built); the
        robot's rows are in `RobotRow`. Every value equals the corresponding entry of `context`.
        """
        mask, q, h, rho, is_robot = self._valid_inputs(q, radius, mask, feat)
        pair0 = (mask & ~is_robot).to(q.dtype)  # (B, M): pair (0, j) exists
        dq0 = q - q[:, :1]  # [b, j] = q_j - q_0 (the reference's dq[b, 0, j]); dq[b, j, 0] = -dq0
        h0 = h[:, :1].expand_as(h)
        pair_in = torch.stack([torch.cat([h0, h, dq0, smooth_norm(dq0).unsqueeze(-1)], dim=-1),
                               torch.cat([h, h0, -dq0, smooth_norm(-dq0).unsqueeze(-1)], dim=-1)], dim=1)
        feats = self.pair_net(pair_in)  # (B, 2, M, hidden): F_0j, F_j0
        f_0j, f_j0 = feats[:, 0], feats[:, 1]
        s = F.softplus(self.f_R(f_0j + f_j0).squeeze(-1)) * pair0
        g = self.f_J(feats).squeeze(-1)
        a = (g[:, 0] - g[:, 1]) * pair0
        w = self.force_scale * F.softplus(self.f_w(f_0j).squeeze(-1)) * pair0
        d, mu, k_g = self._agent_terms(h, mask, is_robot)
        ctx = PHContext(mask, None, d, None, self.lambda_p, mu, k_g, w, rho, social_distance, goal, h[:, 0])
        return ctx, RobotRow(s, a)

    def closed_form_grad(self, q: Tensor, p: Tensor, ctx: PHContext) -> tuple[Tensor, Tensor]:
        """q, p (B, M, 2) -> H (B,), dH/dx (B, M, 4) [dq, dp] written out (the same terms as `hamiltonian`).

        dH/dp_i = mu_i p_i; dH/dq_n (n >= 1) = -w_n sigmoid(-gap_n / l) u_n with u_n = (q_n - q_0) / |q_n - q_0|_eps;
        dH/dq_0 = k_g e / sqrt(|e|^2 + 1) + sum_n w_n sigmoid(-gap_n / l) u_n + softplus'(r) dr/de (e = q_0 - goal,
        r the U_res MLP); padded agents get 0.
        """
        keep = ctx.mask.unsqueeze(-1)
        q = torch.where(keep, q, torch.zeros_like(q))
        p = torch.where(keep, p, torch.zeros_like(p))
        kinetic = 0.5 * (ctx.mu * p.pow(2).sum(-1)).sum(-1)
        e_goal = q[:, 0] - ctx.goal
        root = torch.sqrt(e_goal.pow(2).sum(-1) + 1.0)
        u_goal = ctx.k_g * (root - 1.0)
        ell = self.barrier_length
        rel = q - q[:, :1]
        dist = smooth_norm(rel)
        gap = dist - ctx.rho[:, :1] - ctx.rho - ctx.delta.unsqueeze(-1)
        u_soc = (ctx.w * ell * F.softplus(-gap / ell)).sum(-1)
        push = (ctx.w * torch.sigmoid(-gap / ell) / dist).unsqueeze(-1) * rel  # (B, M, 2) = -dU_soc/dq_n
        energy = kinetic + u_goal + u_soc
        if ctx.side_w is not None:  # U_side = sum_n side_w_n l_s softplus(-sigma c_n / l_s), c_n = h x (q_n - q_0)
            ell_s, sigma = self.side_length, ctx.sigma.unsqueeze(-1)
            lateral = _cross(ctx.side_dir.unsqueeze(1), rel)
            energy = energy + (ctx.side_w * ell_s * F.softplus(-sigma * lateral / ell_s)).sum(-1)
            normal = torch.stack([-ctx.side_dir[:, 1], ctx.side_dir[:, 0]], dim=-1).unsqueeze(1)  # dc_n/dq_n
            push = push + (sigma * ctx.side_w * torch.sigmoid(-sigma * lateral / ell_s)).unsqueeze(-1) * normal
        r, dr = mlp_input_grad(self.res_net, torch.cat([ctx.h0, e_goal], dim=-1))
        u_res = F.softplus(r.squeeze(-1))
        g_res = torch.sigmoid(r) * dr[:, -2:]
        g_q0 = (ctx.k_g / root).unsqueeze(-1) * e_goal + push.sum(1) + g_res
        g_q = torch.cat([g_q0.unsqueeze(1), -push[:, 1:]], dim=1)
        g_p = ctx.mu.unsqueeze(-1) * p
        grad = torch.where(keep, torch.cat([g_q, g_p], dim=-1), torch.zeros_like(torch.cat([g_q, g_p], dim=-1)))
        return energy + u_res, grad

    def robot_force(self, grad_h: Tensor, ctx: PHContext, row: RobotRow) -> Tensor:
        """The robot's p-rows of (J - R) dH/dx (B, 2) from its pair rows: -dH/dq_0 + sum_j A_0j dH/dp_j
        - lambda_p ((d_0 + sum_j s_0j) dH/dp_0 - sum_j s_0j dH/dp_j)."""
        g_q0, g_p = grad_h[:, 0, :2], grad_h[..., 2:]
        damped = (ctx.d[:, 0] + row.s.sum(-1)).unsqueeze(-1) * g_p[:, 0] - (row.s.unsqueeze(-1) * g_p).sum(1)
        return -g_q0 + (row.A.unsqueeze(-1) * g_p).sum(1) - ctx.lambda_p * damped

    def side_terms(self, q: Tensor, p: Tensor, side_mask: Tensor, goal: Tensor,
                   passing_side: Tensor | None) -> dict[str, Tensor]:
        """The PHContext fields of U_side (empty when ``side_force`` is 0 or no side is given), fixed w.r.t. x.

        Heading h = the unit of ``p_0 + 0.1 e_g`` (the input velocity; the goal direction e_g when still);
        gate_n = sigmoid(h . dq_n / 0.1) sigmoid((side_radius - |dq_n|) / 0.1) for the agents of ``side_mask``
        (dq_n = q_n - q_0, robot row excluded): agents ahead and within ``side_radius``;
        side_w = side_force |sigma| gate.
        """
        if self.side_force == 0 or passing_side is None:
            return {}
        if tuple(passing_side.shape) != (q.shape[0],):
            raise ValueError(f"PortHamiltonianLayer: passing_side must have shape {(q.shape[0],)}, "
                             f"got {tuple(passing_side.shape)}")
        q = torch.where(side_mask.unsqueeze(-1), q, torch.zeros_like(q)).detach()
        to_goal = goal - q[:, 0]
        e_g = to_goal / smooth_norm(to_goal).unsqueeze(-1)
        heading = p[:, 0].detach() + 0.1 * e_g
        heading = heading / smooth_norm(heading).unsqueeze(-1)
        rel = q - q[:, :1]
        ahead = (rel * heading.unsqueeze(1)).sum(-1)
        gate = torch.sigmoid(ahead / 0.1) * torch.sigmoid((self.side_radius - smooth_norm(rel)) / 0.1)
        agents = side_mask.bool().clone()
        agents[:, 0] = False
        side_w = self.side_force * passing_side.abs().unsqueeze(-1) * gate * agents.to(q.dtype)
        return {"side_w": side_w, "side_dir": heading, "sigma": passing_side.to(q.dtype)}

    def forward(
        self,
        q: Tensor,
        p: Tensor,
        radius: Tensor,
        mask: Tensor,
        feat: Tensor,
        goal: Tensor,
        v_max: Tensor,
        social_distance: Tensor,
        passing_side: Tensor | None = None,
        side_mask: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """See the class docstring for shapes; returns the dict of action, force, energy (+ debug).

        ``passing_side`` (B,) and ``side_mask`` (B, M) (the agents the side applies to; default ``mask``)
        feed U_side when ``side_force`` > 0; otherwise they are ignored.
        """
        _check_shapes(q, p, radius, mask, feat, goal, v_max, social_distance, self.feat_dim)
        side = self.side_terms(q, p, mask if side_mask is None else side_mask, goal, passing_side)
        if self.fast and not self.debug:
            ctx, row = self.robot_row_context(q, radius, mask, feat, goal, social_distance)
            ctx = ctx._replace(**side)
            energy, grad_h = self.closed_form_grad(q, p, ctx)
            force = self.robot_force(grad_h, ctx, row) + self.r0 * p[:, 0]
            return {"action": clip_norm(p[:, 0] + self.time_step * force, v_max), "force": force, "energy": energy}
        ctx = self.context(q, radius, mask, feat, goal, social_distance)._replace(**side)
        energy, grad_h = self.energy_and_grad(q, p, ctx)
        force = self.flow(grad_h, ctx)[:, 0, 2:] + self.r0 * p[:, 0]
        out = {"action": clip_norm(p[:, 0] + self.time_step * force, v_max), "force": force, "energy": energy}
        if self.debug:
            out["R"], out["J"] = self.matrices(ctx)
            out["grad_H"] = grad_h
        return out


def _cross(a: Tensor, b: Tensor) -> Tensor:
    """2-D cross product a x b = a_x b_y - a_y b_x over the last dim."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _check_shapes(
    q: Tensor, p: Tensor, radius: Tensor, mask: Tensor, feat: Tensor, goal: Tensor, v_max: Tensor,
    social_distance: Tensor, feat_dim: int,
) -> None:
    if q.dim() != 3 or q.shape[-1] != 2:
        raise ValueError(f"PortHamiltonianLayer: q must be (B, M, 2), got {tuple(q.shape)}")
    b, m = q.shape[:2]
    expected = {
        "p": (p, (b, m, 2)), "radius": (radius, (b, m)), "mask": (mask, (b, m)), "feat": (feat, (b, m, feat_dim)),
        "goal": (goal, (b, 2)), "v_max": (v_max, (b,)), "social_distance": (social_distance, (b,)),
    }
    for name, (t, shape) in expected.items():
        if tuple(t.shape) != shape:
            raise ValueError(f"PortHamiltonianLayer: {name} must have shape {shape}, got {tuple(t.shape)}")
