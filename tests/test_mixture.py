"""UniformTanhMixture: log-prob vs MixtureSameFamily, normalisation, pathwise samples, medoid, torchrl losses."""
from __future__ import annotations

import math
import warnings
from typing import Iterator

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule, set_interaction_type
from torch import distributions as D
from torch import nn
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, SACLoss
from torchrl.modules.distributions.utils import has_analytic_entropy

from navidiff import keys
from navidiff.models.mixture import UniformTanhMixture

F64 = torch.float64
LOW, HIGH = torch.tensor([-0.5, -1.0], dtype=F64), torch.tensor([1.5, 1.0], dtype=F64)


pytestmark = pytest.mark.usefixtures("one_thread")


def _params(b: int = 4, k: int = 5, per_component: bool = False, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    loc = 1.5 * torch.randn(b, k, 2, generator=g, dtype=F64)
    shape = (b, k, 2) if per_component else (b, 2)
    return loc, 0.3 + torch.rand(shape, generator=g, dtype=F64)


def _reference(loc: torch.Tensor, scale: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> D.Distribution:
    scale = scale.unsqueeze(-2).expand_as(loc) if scale.ndim == loc.ndim - 1 else scale
    squash = [D.TanhTransform(), D.AffineTransform((high + low) / 2, (high - low) / 2)]
    comp = D.Independent(D.TransformedDistribution(D.Normal(loc, scale), squash), 1)
    weights = D.Categorical(probs=torch.full(loc.shape[:-1], 1.0 / loc.shape[-2], dtype=loc.dtype))
    return D.MixtureSameFamily(weights, comp)


@pytest.mark.parametrize("per_component", [False, True])
def test_log_prob_matches_mixture_same_family(per_component: bool) -> None:
    loc, scale = _params(per_component=per_component)
    dist, ref = UniformTanhMixture(loc, scale, LOW, HIGH), _reference(loc, scale, LOW, HIGH)
    assert dist.batch_shape == (4,) and dist.event_shape == (2,) and dist.components == 5
    g = torch.Generator().manual_seed(3)
    uniform = LOW + (HIGH - LOW) * (0.02 + 0.96 * torch.rand(7, 4, 2, generator=g, dtype=F64))
    for value in (uniform, ref.sample((7,)).clamp(LOW + 1e-4, HIGH - 1e-4)):
        lp = dist.log_prob(value)
        assert lp.shape == (7, 4)
        assert torch.allclose(lp, ref.log_prob(value), atol=1e-5, rtol=0)
    # float32 parameters with scalar bounds [-1, 1] agree with the float64 reference
    value = 0.96 * (2 * torch.rand(7, 4, 2, generator=g, dtype=F64) - 1)
    lp32 = UniformTanhMixture(loc.float(), scale.float(), -1.0, 1.0).log_prob(value.float())
    ones = torch.ones(2, dtype=F64)
    assert lp32.dtype == torch.float32
    assert torch.allclose(lp32.double(), _reference(loc, scale, -ones, ones).log_prob(value), atol=1e-4)


def test_log_prob_finite_at_box_edges() -> None:
    loc, scale = _params()
    dist = UniformTanhMixture(loc.float(), scale.float(), LOW.float(), HIGH.float())
    edges = torch.stack([LOW, HIGH]).float().unsqueeze(1).expand(2, 4, 2)
    assert torch.isfinite(dist.log_prob(edges)).all()


def test_density_integrates_to_one() -> None:
    loc = torch.tensor([[[0.3, -0.4], [-0.8, 0.9], [1.2, 0.1]]], dtype=F64)
    scale = torch.tensor([[0.5, 0.6]], dtype=F64)
    dist, n = UniformTanhMixture(loc, scale, LOW, HIGH), 500
    cells = [lo + (hi - lo) * (torch.arange(n, dtype=F64) + 0.5) / n for lo, hi in zip(LOW, HIGH)]
    grid = torch.stack(torch.meshgrid(*cells, indexing="ij"), -1).reshape(-1, 1, 2)
    cell_area = torch.prod((HIGH - LOW) / n)
    mass = (dist.log_prob(grid).exp() * cell_area).sum().item()
    assert mass == pytest.approx(1.0, abs=2e-3)  # 0.999997 measured


def test_rsample_in_box_pathwise_and_matches_reference() -> None:
    loc, scale = _params()
    loc.requires_grad_(True)
    scale.requires_grad_(True)
    dist = UniformTanhMixture(loc, scale, LOW, HIGH)
    torch.manual_seed(0)
    a = dist.rsample((20_000,))
    assert a.shape == (20_000, 4, 2) and ((a >= LOW) & (a <= HIGH)).all()
    (a * torch.tensor([1.0, -2.0], dtype=F64)).sum().backward()
    for p in (loc, scale):
        assert torch.isfinite(p.grad).all() and (p.grad.abs().sum(-1) > 0).all()
    with torch.no_grad():
        ref = _reference(loc, scale, LOW, HIGH).sample((20_000,))
    se = torch.sqrt(a.detach().var(0) / 20_000 + ref.var(0) / 20_000)
    assert ((a.detach().mean(0) - ref.mean(0)).abs() < 4.5 * se).all()
    assert ((a.detach().std(0) - ref.std(0)).abs() < 0.02).all()
    assert not dist.sample((3,)).requires_grad


def test_rsample_and_log_prob_scores_the_same_draw() -> None:
    loc, scale = _params()
    dist = UniformTanhMixture(loc, scale, LOW, HIGH)
    a, lp = dist.rsample_and_log_prob((6,))
    assert a.shape == (6, 4, 2) and lp.shape == (6, 4)
    assert torch.allclose(lp, dist.log_prob(a), atol=1e-6)
    a2, lp2 = dist.sample_and_log_prob()
    assert a2.shape == (4, 2) and torch.allclose(lp2, dist.log_prob(a2), atol=1e-6)


def test_deterministic_sample_is_the_medoid_not_the_mean() -> None:
    box = [(0.5, 0.5), (0.6, 0.5), (0.4, 0.52), (-0.9, -0.9)]  # 3 clustered + 1 outlier, in [-1, 1]^2
    actions = torch.tensor([box, box[::-1]], dtype=F64)  # second row: same set, other order
    dist = UniformTanhMixture(torch.atanh(actions), torch.full((2, 2), 0.3, dtype=F64), -1.0, 1.0)
    expected = torch.tensor([[0.5, 0.5], [0.5, 0.5]], dtype=F64)
    for value in (dist.deterministic_sample, dist.mode, dist.median):
        assert value.shape == (2, 2) and torch.allclose(value, expected, atol=1e-12)
    assert (actions.mean(1) - expected).norm(dim=-1).min() > 0.3  # the mean is far from every candidate
    # on a boxed dist: the medoid of box(tanh(loc)) in action space
    loc, scale = _params()
    boxed = UniformTanhMixture(loc, scale, LOW, HIGH)
    acts = (HIGH + LOW) / 2 + (HIGH - LOW) / 2 * torch.tanh(loc)
    cost = torch.cdist(acts, acts).sum(-1)
    assert torch.allclose(boxed.deterministic_sample, acts[torch.arange(4), cost.argmin(-1)])


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="high > low"):
        UniformTanhMixture(torch.zeros(2, 3, 2), torch.ones(2, 2), torch.ones(2), -torch.ones(2))
    with pytest.raises(ValueError, match="loc"):
        UniformTanhMixture(torch.zeros(2), torch.ones(2))
    # torchrl >= 0.15 decides "analytic entropy" per class and would call it: none must be defined
    assert "entropy" not in vars(UniformTanhMixture)
    assert not has_analytic_entropy(UniformTanhMixture(*_params()))


# --- torchrl: actor, PPO and SAC on a tiny fake batch ------------------------------------------------
OBS, B, K = "observation", 8, 4
LOW32, HIGH32 = LOW.float(), HIGH.float()


class _Params(nn.Module):
    """obs (B, 3) -> candidate locations (B, K, 2), scale (B, 2)."""

    def __init__(self) -> None:
        super().__init__()
        self.loc, self.scale = nn.Linear(3, K * 2), nn.Linear(3, 2)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.loc(obs).unflatten(-1, (K, 2)), 0.1 + nn.functional.softplus(self.scale(obs))


class _Q(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Linear(5, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], -1))


def _actor() -> ProbabilisticActor:
    torch.manual_seed(0)
    return ProbabilisticActor(
        TensorDictModule(_Params(), in_keys=[OBS], out_keys=[keys.CAND_ACTIONS, keys.SCALE]),
        in_keys={"loc": keys.CAND_ACTIONS, "scale": keys.SCALE},
        out_keys=[keys.ACTION],
        distribution_class=UniformTanhMixture,
        distribution_kwargs={"low": LOW32, "high": HIGH32},
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
    )


def _rollout(actor: ProbabilisticActor) -> TensorDict:
    td = TensorDict({OBS: torch.randn(B, 3, generator=torch.Generator().manual_seed(1))}, batch_size=[B])
    with torch.no_grad(), set_interaction_type(InteractionType.RANDOM):
        actor(td)
    return td


def _actor_grads_ok(actor: ProbabilisticActor) -> bool:
    grads = [p.grad for p in actor.parameters()]
    return all(g is not None and torch.isfinite(g).all() for g in grads) and sum(g.abs().sum() for g in grads) > 0


def test_probabilistic_actor_writes_action_and_log_prob() -> None:
    actor = _actor()
    td = _rollout(actor)
    a, lp = td[keys.ACTION], td[keys.ACTION_LOG_PROB]
    assert a.shape == (B, 2) and lp.shape == (B,) and ((a >= LOW32) & (a <= HIGH32)).all()
    assert td[keys.CAND_ACTIONS].shape == (B, K, 2)
    dist = actor.get_dist(td)
    assert isinstance(dist, UniformTanhMixture) and torch.allclose(lp, dist.log_prob(a), atol=1e-4)
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        det = actor(td.exclude(keys.ACTION))[keys.ACTION]
    assert torch.equal(det, dist.deterministic_sample)


@pytest.mark.parametrize("entropy_coeff", [0.0, 0.01])
def test_clip_ppo_loss_first_pass(entropy_coeff: float) -> None:
    actor = _actor()
    critic = ValueOperator(nn.Linear(3, 1), in_keys=[OBS])
    td = _rollout(actor)
    g = torch.Generator().manual_seed(2)
    td["advantage"], td["value_target"] = torch.randn(B, 1, generator=g), torch.randn(B, 1, generator=g)
    loss_fn = ClipPPOLoss(actor, critic, entropy_coeff=entropy_coeff, critic_coeff=1.0, loss_critic_type="l2")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Monte-Carlo entropy fallback warns by design
        out = loss_fn(td)
    assert abs(out["kl_approx"].item()) < 1e-5 and out["ESS"].item() == pytest.approx(1.0, abs=1e-5)
    assert out["mean_ratio"].item() == pytest.approx(1.0, abs=1e-4)
    assert out["loss_objective"].item() == pytest.approx(-td["advantage"].mean().item(), abs=1e-4)
    assert torch.isfinite(out["entropy"]) and torch.isfinite(out["loss_critic"])
    total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    assert out["loss_entropy"].item() == pytest.approx(-entropy_coeff * out["entropy"].item(), rel=1e-4, abs=1e-8)
    total.backward()
    assert _actor_grads_ok(actor)


@pytest.mark.filterwarnings("ignore:No target network updater")
def test_sac_loss_runs_with_pathwise_actor() -> None:
    actor = _actor()
    qvalue = ValueOperator(_Q(), in_keys=[OBS, keys.ACTION], out_keys=["state_action_value"])
    td = _rollout(actor)
    g = torch.Generator().manual_seed(3)
    td["next"] = TensorDict(
        {OBS: torch.randn(B, 3, generator=g), keys.REWARD: torch.randn(B, 1, generator=g),
         keys.DONE: torch.zeros(B, 1, dtype=torch.bool), keys.TERMINATED: torch.zeros(B, 1, dtype=torch.bool)},
        batch_size=[B],
    )
    loss_fn = SACLoss(actor, qvalue, loss_function="l2", alpha_init=0.1, target_entropy=-2)
    out = loss_fn(td)
    for name in ("loss_actor", "loss_qvalue", "loss_alpha"):
        assert out[name].ndim == 0 and torch.isfinite(out[name]), name
    assert out["alpha"].item() == pytest.approx(0.1) and math.isfinite(out["entropy"].item())
    out["loss_actor"].backward()
    assert _actor_grads_ok(actor)
