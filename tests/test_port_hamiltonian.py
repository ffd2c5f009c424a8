"""PortHamiltonianLayer (model_design.md 3.5): structure of R / J, passivity, energy decay, exact matching,
derivatives, grad-mode handling, invariances, a hand-computed case, the documented initialisation."""
from __future__ import annotations

import pytest
import torch
from torch import Tensor, nn

from navidiff.models.port_hamiltonian import PHContext, PortHamiltonianLayer

B, M, D = 8, 6, 8
GARBAGE = 1e3


pytestmark = pytest.mark.usefixtures("one_thread")


def _layer(randomize: bool = True, seed: int = 0, **kw: object) -> PortHamiltonianLayer:
    """float64 layer; ``randomize`` gives the zero-initialised last layers (f_J, f_w, U_res) random weights."""
    torch.manual_seed(seed)
    layer = PortHamiltonianLayer(D, hidden=16, **kw).double()
    if randomize:
        with torch.no_grad():
            for net in (layer.f_J, layer.f_w, layer.res_net, layer.agent_head, layer.f_R):
                nn.init.normal_(net[-1].weight, std=0.5)
    return layer


def _inputs(seed: int = 0, b: int = B, m: int = M, n_pad: int = 2) -> dict[str, Tensor]:
    """Random float64 scene; the last ``n_pad`` agents of sample 0 (and the last of every sample) are padded."""
    g = torch.Generator().manual_seed(seed)
    kw = {"generator": g, "dtype": torch.float64}
    mask = torch.ones(b, m, dtype=torch.bool)
    if n_pad:
        mask[:, -1] = False
        mask[0, m - n_pad :] = False
    x = {
        "q": 2.0 * torch.randn(b, m, 2, **kw),
        "p": torch.randn(b, m, 2, **kw),
        "radius": 0.2 + 0.2 * torch.rand(b, m, **kw),
        "mask": mask,
        "feat": torch.randn(b, m, D, **kw),
        "goal": 4.0 * torch.randn(b, 2, **kw),
        "v_max": 0.5 + torch.rand(b, **kw),
        "social_distance": 0.1 + 0.2 * torch.rand(b, **kw),
    }
    for k in ("q", "p", "radius", "feat"):  # padded slots hold garbage
        x[k] = torch.where(_bcast(~mask, x[k]), torch.full_like(x[k], GARBAGE), x[k])
    return x


def _bcast(mask: Tensor, like: Tensor) -> Tensor:
    return mask.reshape(*mask.shape, *([1] * (like.dim() - mask.dim())))


def _ctx(layer: PortHamiltonianLayer, x: dict[str, Tensor]) -> PHContext:
    return layer.context(x["q"], x["radius"], x["mask"], x["feat"], x["goal"], x["social_distance"])


def _slots(mask: Tensor) -> Tensor:
    """(B, M) agent mask -> (B, 4M) mask of the interleaved state entries."""
    return mask.repeat_interleave(4, dim=-1)


def test_R_symmetric_psd_and_zero_on_padded_agents() -> None:
    layer, x = _layer(debug=True), _inputs()
    out = layer(**x)
    r = out["R"]
    assert r.shape == (B, 4 * M, 4 * M)
    assert torch.equal(r, r.transpose(1, 2))
    assert torch.linalg.eigvalsh(r).min() >= -1e-10
    pad = (~_slots(x["mask"])).unsqueeze(-1).expand_as(r)
    assert r[pad].abs().max() == 0 and r.transpose(1, 2)[pad].abs().max() == 0  # padded rows and columns
    # q-rows and q-columns (both coordinates, layout [qx, qy, px, py] per agent) are never damped
    # (lambda_q = 0); the p-block of every real agent is
    q_rows = torch.tensor([1, 1, 0, 0], dtype=torch.bool).repeat(M)
    assert r[:, q_rows].abs().max() == 0 and r[:, :, q_rows].abs().max() == 0
    p_diag = torch.diagonal(r, dim1=1, dim2=2)[:, ~q_rows]  # (B, 2M): pxx, pyy of each agent
    real_p = x["mask"].repeat_interleave(2, dim=-1)
    assert (p_diag[real_p] > 0).all() and (p_diag[~real_p] == 0).all()
    assert torch.linalg.eigvalsh(r).max() > 0.1


def test_J_skew_and_energy_neutral() -> None:
    layer, x = _layer(debug=True), _inputs()
    j = layer(**x)["J"]
    assert torch.equal(j, -j.transpose(1, 2))
    v = torch.randn(B, 4 * M, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    assert (v.transpose(1, 2) @ j @ v).abs().max() < 1e-12
    ctx = _ctx(layer, x)
    assert ctx.A.abs().max() > 1e-3  # the pairwise coupling is really exercised


def test_dense_matrices_match_matrix_free_flow_and_power_balance() -> None:
    """(J - R) grad H from the debug matrices equals `flow`; dH/dt - u^T y = -grad H^T R grad H <= 0."""
    layer, x = _layer(debug=True), _inputs()
    out = layer(**x)
    gh = out["grad_H"].reshape(B, 4 * M, 1)
    dense = (out["J"] - out["R"]) @ gh
    flow = layer.flow(out["grad_H"], _ctx(layer, x)).reshape(B, 4 * M, 1)
    torch.testing.assert_close(dense, flow, rtol=1e-12, atol=1e-12)
    g_mat = torch.zeros(4 * M, 2, dtype=torch.float64)
    g_mat[2, 0] = g_mat[3, 1] = 1.0  # actuated rows: the robot's momentum
    u = 5.0 * torch.randn(B, 2, 1, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    h_dot = (gh.transpose(1, 2) @ (dense + g_mat @ u)).flatten()
    supply = (u.transpose(1, 2) @ g_mat.T @ gh).flatten()
    dissipation = (gh.transpose(1, 2) @ out["R"] @ gh).flatten()
    assert (h_dot - supply).max() <= 1e-10
    torch.testing.assert_close(h_dot - supply, -dissipation, rtol=1e-10, atol=1e-10)
    assert dissipation.min() > 0  # every sample really dissipates


def _rk4_energies(layer: PortHamiltonianLayer, x: dict[str, Tensor], ctx: PHContext, steps: int, dt: float) -> Tensor:
    state = torch.cat([x["q"], x["p"]], dim=-1)

    def f(s: Tensor) -> Tensor:
        return layer.closed_loop(s[..., :2], s[..., 2:], ctx)

    energies = [layer.hamiltonian(state[..., :2], state[..., 2:], ctx)]
    with torch.no_grad():
        for _ in range(steps):
            k1 = f(state)
            k2 = f(state + 0.5 * dt * k1)
            k3 = f(state + 0.5 * dt * k2)
            k4 = f(state + dt * k3)
            state = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            energies.append(layer.hamiltonian(state[..., :2], state[..., 2:], ctx))
    return torch.stack(energies, dim=-1)  # (B, steps + 1)


def test_energy_decays_along_closed_loop_and_is_conserved_without_R() -> None:
    layer, x = _layer(), _inputs(b=4)
    with torch.no_grad():
        ctx = _ctx(layer, x)
    energies = _rk4_energies(layer, x, ctx, steps=200, dt=1e-2)
    assert torch.isfinite(energies).all()
    assert (energies[:, 1:] - energies[:, :-1]).max() <= 1e-10
    assert (energies[:, -1] < energies[:, 0] - 1e-2).all()
    lossless = _rk4_energies(layer, x, ctx._replace(lambda_p=torch.zeros_like(ctx.lambda_p)), steps=200, dt=1e-2)
    drift = (lossless - lossless[:, :1]).abs().max(-1).values / lossless[:, 0].abs().clamp(min=1.0)
    assert drift.max() < 1e-5
    assert (energies[:, -1] - energies[:, 0]).abs().min() > 1e3 * (lossless[:, -1] - lossless[:, 0]).abs().max()


def test_exact_matching_of_robot_q_rows() -> None:
    layer, x = _layer(), _inputs()
    flow = layer.closed_loop(x["q"], x["p"], _ctx(layer, x))
    assert (flow[:, 0, :2] - x["p"][:, 0]).abs().max() <= 1e-12
    assert flow[~x["mask"]].abs().max() == 0  # padded agents do not move


def test_gradcheck_action_and_finite_difference_grad_H() -> None:
    torch.manual_seed(1)
    layer = PortHamiltonianLayer(3, hidden=6, r0=0.3).double()
    with torch.no_grad():
        for net in (layer.f_J, layer.f_w, layer.res_net):
            nn.init.normal_(net[-1].weight, std=0.5)
    g = torch.Generator().manual_seed(5)
    q = torch.randn(2, 3, 2, dtype=torch.float64, generator=g, requires_grad=True)
    p = torch.randn(2, 3, 2, dtype=torch.float64, generator=g, requires_grad=True)
    feat = torch.randn(2, 3, 3, dtype=torch.float64, generator=g, requires_grad=True)
    mask = torch.tensor([[True, True, False], [True, True, True]])
    rest = (0.3 * torch.ones(2, 3, dtype=torch.float64), mask)
    goal = torch.tensor([[3.0, 0.5], [-1.0, 2.0]], dtype=torch.float64)
    v_max = torch.tensor([50.0, 0.3], dtype=torch.float64)  # sample 0 unclipped, sample 1 clipped
    social = torch.tensor([0.2, 0.25], dtype=torch.float64)

    def fn(q: Tensor, p: Tensor, feat: Tensor) -> tuple[Tensor, Tensor]:
        out = layer(q, p, *rest, feat, goal, v_max, social)
        return out["action"], out["energy"]

    assert torch.autograd.gradcheck(fn, (q, p, feat), eps=1e-6, atol=1e-6)

    x = _inputs(seed=2, b=3)
    model = _layer()
    ctx = _ctx(model, x)
    state = torch.cat([x["q"], x["p"]], dim=-1)
    _, grad = model.energy_and_grad(x["q"], x["p"], ctx)
    h = 1e-6
    fd = torch.zeros_like(state)
    for k in range(4 * M):
        e = torch.zeros(4 * M, dtype=torch.float64)
        e[k] = h
        e = e.reshape(M, 4)
        plus, minus = state + e, state - e
        h_plus = model.hamiltonian(plus[..., :2], plus[..., 2:], ctx)
        h_minus = model.hamiltonian(minus[..., :2], minus[..., 2:], ctx)
        fd[:, k // 4, k % 4] = (h_plus - h_minus) / (2 * h)
    torch.testing.assert_close(grad, fd, rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("fast", [True, False])
def test_no_grad_matches_grad_mode_and_inference_mode(fast: bool) -> None:
    layer, x = _layer(fast=fast), _inputs()
    x["feat"].requires_grad_()
    with_grad = layer(**x)
    assert with_grad["action"].requires_grad
    with torch.no_grad():
        without = layer(**x)
    assert not without["action"].requires_grad and not without["energy"].requires_grad
    for k in ("action", "force", "energy"):
        torch.testing.assert_close(without[k], with_grad[k].detach(), rtol=0, atol=1e-14)
    if fast:  # closed-form dH/dx: no autograd needed, so inference mode works and gives the same numbers
        with torch.inference_mode():
            inf = layer(**x)
        for k in ("action", "force", "energy"):
            torch.testing.assert_close(inf[k], without[k], rtol=0, atol=0)
    else:
        with torch.inference_mode(), pytest.raises(RuntimeError, match="inference_mode.*no_grad"):
            layer(**x)


@pytest.mark.parametrize("seed", [0, 3])
def test_fast_path_equals_autograd_reference(seed: int) -> None:
    """Robot-row context + closed-form dH/dx == full context + autograd: outputs, parameter and input gradients."""
    layer, x = _layer(seed=seed), _inputs(seed=seed)
    x["feat"].requires_grad_()
    x["q"].requires_grad_()
    weights = torch.randn(B, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    results = {}
    for fast in (True, False):
        layer.fast = fast
        layer.zero_grad()
        x["feat"].grad = x["q"].grad = None
        out = layer(**x)
        ((out["action"] * weights).sum() + out["energy"].sum() + out["force"].pow(2).sum()).backward()
        grads = {n: prm.grad.clone() for n, prm in layer.named_parameters()}
        results[fast] = (out, grads, x["feat"].grad.clone(), x["q"].grad.clone())
    (fo, fg, ff, fq), (ro, rg, rf, rq) = results[True], results[False]
    for k in ("action", "force", "energy"):
        torch.testing.assert_close(fo[k], ro[k], rtol=1e-12, atol=1e-12)
    assert set(fg) == set(rg)
    for n in rg:
        torch.testing.assert_close(fg[n], rg[n], rtol=1e-10, atol=1e-12, msg=n)
    torch.testing.assert_close(ff, rf, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(fq, rq, rtol=1e-10, atol=1e-12)
    assert ro["action"].abs().min() > 0 and fg["res_net.4.weight"].abs().sum() > 0  # a non-trivial case


def test_closed_form_grad_equals_autograd_of_H() -> None:
    layer, x = _layer(), _inputs(seed=4)
    ctx = _ctx(layer, x)
    row_ctx, _ = layer.robot_row_context(x["q"], x["radius"], x["mask"], x["feat"], x["goal"], x["social_distance"])
    energy, grad = layer.energy_and_grad(x["q"], x["p"], ctx)
    energy_cf, grad_cf = layer.closed_form_grad(x["q"], x["p"], row_ctx)
    torch.testing.assert_close(energy_cf, energy, rtol=1e-13, atol=1e-13)
    torch.testing.assert_close(grad_cf, grad, rtol=1e-12, atol=1e-12)  # every agent's [dq, dp], padded rows 0


def test_invariance_to_permutation_padding_and_translation() -> None:
    layer, x = _layer(), _inputs()
    ref = layer(**x)

    def check(y: dict[str, Tensor]) -> None:
        out = layer(**y)
        for k in ("action", "force", "energy"):
            torch.testing.assert_close(out[k], ref[k], rtol=1e-10, atol=1e-10)

    perm = torch.tensor([0, 4, 2, 5, 1, 3])
    check({k: v[:, perm] if k in ("q", "p", "radius", "mask", "feat") else v for k, v in x.items()})
    y = dict(x)
    for k, value in (("q", float("nan")), ("p", float("inf")), ("radius", -7e2), ("feat", float("nan"))):
        y[k] = torch.where(_bcast(~x["mask"], x[k]), torch.full_like(x[k], value), x[k])
    check(y)
    shift = torch.tensor([3.7, -12.1], dtype=torch.float64)
    check({**x, "q": x["q"] + shift, "goal": x["goal"] + shift})


def test_parameters_of_H_and_features_get_gradients_through_grad_H() -> None:
    for randomize in (False, True):
        layer, x = _layer(randomize=randomize), _inputs()
        x["feat"].requires_grad_()
        layer(**x)["action"].pow(2).sum().backward()
        assert x["feat"].grad.abs().sum() > 0
        assert x["feat"].grad[~x["mask"]].abs().max() == 0  # padded features play no part
        assert layer.theta.grad.abs() > 0
        k_g_row = layer.agent_head[-1].weight.grad[2]
        assert k_g_row.abs().sum() > 0
        # U_res only enters the action through grad H: nonzero means the second-order graph exists
        assert layer.res_net[-1].weight.grad.abs().sum() > 0
        if randomize:
            assert all(prm.grad.abs().sum() > 0 for prm in layer.parameters())


def test_hand_computed_robot_only_case() -> None:
    layer = _layer(randomize=False, r0=0.5)
    g = torch.Generator().manual_seed(6)
    q = torch.randn(B, 1, 2, dtype=torch.float64, generator=g)
    p = torch.randn(B, 1, 2, dtype=torch.float64, generator=g)
    feat = torch.randn(B, 1, D, dtype=torch.float64, generator=g)
    goal = 3.0 * torch.randn(B, 2, dtype=torch.float64, generator=g)
    v_max = torch.full((B,), 1.5, dtype=torch.float64)
    v_max[:2] = 0.2  # some samples clipped
    args = (q, p, torch.full((B, 1), 0.3, dtype=torch.float64), torch.ones(B, 1, dtype=torch.bool), feat, goal)
    out = layer(*args, v_max, torch.full((B,), 0.2, dtype=torch.float64))
    raw = layer.agent_head(feat[:, 0])
    k_g = 10.0 * torch.nn.functional.softplus(raw[:, 2])
    d0 = torch.nn.functional.softplus(raw[:, 0])
    lam = torch.nn.functional.softplus(layer.theta)
    e = q[:, 0] - goal
    u = -k_g[:, None] * e / torch.sqrt(1.0 + e.pow(2).sum(-1, keepdim=True)) - (lam * d0 - 0.5)[:, None] * p[:, 0]
    a = p[:, 0] + 0.25 * u
    a = a * torch.clamp(v_max / a.norm(dim=-1), max=1.0)[:, None]
    torch.testing.assert_close(out["force"], u, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out["action"], a, rtol=1e-12, atol=1e-12)
    assert (out["action"][:2].norm(dim=-1) - 0.2).abs().max() < 1e-10


@pytest.mark.parametrize("v_max", [1.0, 0.6])
def test_initialisation_drives_towards_goal_at_v_max(v_max: float) -> None:
    layer = PortHamiltonianLayer(D)  # float32, default sizes, as in training
    g = torch.Generator().manual_seed(7)
    angle = 2 * torch.pi * torch.rand(B, generator=g)
    direction = torch.stack([angle.cos(), angle.sin()], dim=-1)
    goal = (5.0 + 5.0 * torch.rand(B, 1, generator=g)) * direction
    q = torch.zeros(B, M, 2)
    q[:, 1:] = 15.0 + torch.rand(B, M - 1, 2, generator=g)  # humans far away and idle
    mask = torch.ones(B, M, dtype=torch.bool)
    common = (torch.full((B, M), 0.3), mask, torch.randn(B, M, D, generator=g), goal, torch.full((B,), v_max))
    for speed in (0.0, v_max):
        p = torch.zeros(B, M, 2)
        p[:, 0] = speed * direction
        with torch.no_grad():
            action = layer(q, p, *common, torch.full((B,), 0.2))["action"]
        assert (action.norm(dim=-1) - v_max).abs().max() < 0.03 * v_max
        assert (torch.nn.functional.cosine_similarity(action, direction, dim=-1) > 0.999).all()
    ctx = layer.context(q, common[0], mask, common[2], goal, torch.full((B,), 0.2))
    torch.testing.assert_close(ctx.k_g, torch.full((B,), 5.0), rtol=0.02, atol=0)
    torch.testing.assert_close(ctx.d, torch.full((B, M), 4.0), rtol=0.02, atol=0)
    torch.testing.assert_close(ctx.lambda_p, torch.tensor(1.0))
    assert ctx.A.abs().max() == 0


@pytest.mark.parametrize(
    "field, value",
    [
        ("feat_dim", 0), ("hidden", -3), ("time_step", 0.0), ("barrier_length", -0.1),
        ("force_scale", float("nan")), ("r0", -1.0), ("side_force", -1.0), ("side_length", 0.0),
        ("side_radius", float("inf")),
    ],
)
def test_bad_constructor_values_name_the_field(field: str, value: float) -> None:
    kw = {"feat_dim": 4, field: value}
    with pytest.raises(ValueError, match=rf"{field}={value}"):
        PortHamiltonianLayer(**kw)


def _side_inputs(seed: int) -> dict[str, Tensor]:
    """`_inputs` with agents spread within U_side's 3 m gate and a passing side of -1, 0 or +1 per sample."""
    x = _inputs(seed=seed)
    x["q"] = torch.where(_bcast(x["mask"], x["q"]), 0.6 * x["q"], x["q"])
    x["passing_side"] = torch.tensor([1.0, -1.0, 0.0, 1.0, -1.0, 1.0, -1.0, 1.0], dtype=torch.float64)
    return x


@pytest.mark.parametrize("seed", [0, 5])
def test_passing_side_potential_closed_form_equals_autograd(seed: int) -> None:
    """With U_side on, the fast path (closed-form dH/dx) equals the autograd reference: outputs and gradients."""
    layer, x = _layer(seed=seed, side_force=2.0), _side_inputs(seed)
    x["feat"].requires_grad_()
    results = {}
    for fast in (True, False):
        layer.fast = fast
        layer.zero_grad()
        x["feat"].grad = None
        out = layer(**x)
        (out["action"].sum() + out["energy"].sum() + out["force"].pow(2).sum()).backward()
        results[fast] = (out, {n: prm.grad.clone() for n, prm in layer.named_parameters()}, x["feat"].grad.clone())
    (fo, fg, ff), (ro, rg, rf) = results[True], results[False]
    for k in ("action", "force", "energy"):
        torch.testing.assert_close(fo[k], ro[k], rtol=1e-12, atol=1e-12)
    for n in rg:
        torch.testing.assert_close(fg[n], rg[n], rtol=1e-10, atol=1e-12, msg=n)
    torch.testing.assert_close(ff, rf, rtol=1e-10, atol=1e-12)
    side = layer.side_terms(x["q"], x["p"], x["mask"], x["goal"], x["passing_side"])
    assert side["side_w"][:, 1:].max() > 0.5 and side["side_w"][2].abs().max() == 0  # gated in; side 0: none
    off = layer(**{k: v for k, v in x.items() if k != "passing_side"})  # no side given: U_side absent
    assert not torch.allclose(off["force"], fo["force"])
    torch.testing.assert_close(off["force"][2], fo["force"][2], rtol=1e-12, atol=1e-12)


def test_passing_side_force_by_hand() -> None:
    """Robot at rest at the origin, goal (4, 0), one human 1 m straight ahead (lateral offset c = 0):
    gate = sigmoid(1 / 0.1) sigmoid((3 - 1) / 0.1), the human's side weight w_s = 2 gate, and
    -dU_side/dq_0 = -sigma w_s sigmoid(0) n with n = (0, 1) the left normal of the heading (1, 0):
    passing on the right (sigma = +1) pushes the robot to -y (its right), on the left to +y."""
    layer = _layer(randomize=False, side_force=2.0)
    q = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]], dtype=torch.float64).repeat(3, 1, 1)
    kw = {"q": q, "p": torch.zeros_like(q), "radius": torch.full((3, 2), 0.3, dtype=torch.float64),
          "mask": torch.ones(3, 2, dtype=torch.bool), "feat": torch.zeros(3, 2, D, dtype=torch.float64),
          "goal": torch.tensor([[4.0, 0.0]] * 3, dtype=torch.float64), "v_max": torch.ones(3, dtype=torch.float64),
          "social_distance": torch.zeros(3, dtype=torch.float64)}
    side = torch.tensor([1.0, -1.0, 0.0], dtype=torch.float64)
    with_side = layer(**kw, passing_side=side)["force"]
    without = layer(**kw, passing_side=torch.zeros(3, dtype=torch.float64))["force"]
    gate = torch.sigmoid(torch.tensor(10.0, dtype=torch.float64)) * torch.sigmoid(torch.tensor(20.0, dtype=torch.float64))
    expected = -side.unsqueeze(-1) * 2.0 * gate * 0.5 * torch.tensor([0.0, 1.0], dtype=torch.float64)
    torch.testing.assert_close(with_side - without, expected, rtol=1e-6, atol=1e-9)  # smooth_norm's eps: ~5e-8
    assert with_side[0, 1] < 0 < with_side[1, 1]
