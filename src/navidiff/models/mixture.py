"""Equal-weight mixture of tanh-Gaussians in an action box: the policy head over the LED candidates.

``pi(a | s) = (1/K) sum_k N(z; loc_k, diag scale_k^2) |dz/da|`` with ``z = atanh(u)`` and
``a = low + (high - low) (u + 1) / 2``. The weights are fixed, so a draw picks a component uniformly
(independent of the parameters) and is pathwise in the chosen ``loc`` / ``scale``: stock
``ClipPPOLoss`` gets an exact log-prob and stock ``SACLoss`` a reparameterised sample
(docs/model_design.md section 5, option A).

torchrl >= 0.15 decides at class level whether a distribution has an analytic entropy, so this
class deliberately defines no ``entropy`` method: the losses fall back to a Monte-Carlo estimate.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.distributions import Distribution, constraints

from navidiff.models.heads import DeterministicModes

_LOG2 = math.log(2.0)


class UniformTanhMixture(DeterministicModes, Distribution):
    """Uniform mixture over K tanh-Gaussian components in the box ``[low, high]``.

    Args:
        loc: (*b, K, A) pre-tanh component locations (e.g. ``cand_actions`` of `LeapfrogHead`).
        scale: (*b, A) shared or (*b, K, A) per-component pre-tanh standard deviations (> 0).
        low, high: (A,) tensors (or floats) bounding the action box, ``high > low``.

    No argument validation (``arg_constraints`` is empty, ``validate_args=False``); ``mean`` is
    not defined, so ``InteractionType.MEAN`` fails loudly.

    ``batch_shape = loc.shape[:-2]``, ``event_shape = (A,)``; ``log_prob`` returns (*s, *b).
    ``deterministic_sample`` (= ``mode`` = ``median``) is the medoid candidate in action space,
    never the mixture mean (averaging two avoidance modes can steer into the obstacle between them).
    """

    arg_constraints: dict = {}
    has_rsample = True

    def __init__(self, loc: Tensor, scale: Tensor, low: Tensor | float = -1.0, high: Tensor | float = 1.0) -> None:
        if loc.ndim < 2:
            raise ValueError(f"UniformTanhMixture: loc must be (*b, K, A), got shape {tuple(loc.shape)}")
        if scale.ndim == loc.ndim - 1:
            scale = scale.unsqueeze(-2)
        self.loc, self.scale = torch.broadcast_tensors(loc, scale)
        low = torch.as_tensor(low, dtype=loc.dtype, device=loc.device)
        high = torch.as_tensor(high, dtype=loc.dtype, device=loc.device)
        if not bool((high > low).all()):
            raise ValueError(f"UniformTanhMixture: need high > low, got low={low.tolist()}, high={high.tolist()}")
        self.low, self.high = low, high
        self._center, self._half = (high + low) / 2, (high - low) / 2
        super().__init__(loc.shape[:-2], loc.shape[-1:], validate_args=False)

    @property
    def components(self) -> int:
        return self.loc.shape[-2]

    @property
    def support(self) -> constraints.Constraint:
        return constraints.independent(constraints.interval(self.low, self.high), 1)

    def _box(self, u: Tensor) -> Tensor:
        return self._center + self._half * u

    def _draw_z(self, sample_shape: torch.Size | tuple[int, ...]) -> Tensor:
        """Pre-tanh draw (*s, *b, A): a uniform component per element, then its Gaussian."""
        shape = torch.Size(sample_shape) + self.batch_shape
        k, a = self.loc.shape[-2:]
        tau = torch.randint(0, k, shape, device=self.loc.device)
        index = tau[..., None, None].expand(*shape, 1, a)
        loc = self.loc.expand(*shape, k, a).gather(-2, index).squeeze(-2)
        scale = self.scale.expand(*shape, k, a).gather(-2, index).squeeze(-2)
        return loc + scale * torch.randn(loc.shape, dtype=loc.dtype, device=loc.device)

    def _log_prob_z(self, z: Tensor) -> Tensor:
        """log pi(a) from the pre-tanh value z (*s, *b, A) -> (*s, *b)."""
        zk = z.unsqueeze(-2)
        log_n = -0.5 * ((zk - self.loc) / self.scale) ** 2 - self.scale.log() - 0.5 * math.log(2 * math.pi)
        log_mix = torch.logsumexp(log_n.sum(-1), dim=-1) - math.log(self.components)
        # log |da/dz| = log(half) + log(1 - tanh(z)^2), the second term written without cancellation
        log_jac = self._half.log() + 2.0 * (_LOG2 - z - F.softplus(-2.0 * z))
        return log_mix - log_jac.sum(-1)

    def rsample(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> Tensor:
        """Reparameterised action (*s, *b, A) in the box."""
        return self._box(torch.tanh(self._draw_z(sample_shape)))

    def sample(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def rsample_and_log_prob(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> tuple[Tensor, Tensor]:
        """Action and its log-prob scored on the exact pre-tanh draw (no atanh round trip near saturation)."""
        z = self._draw_z(sample_shape)
        return self._box(torch.tanh(z)), self._log_prob_z(z)

    def sample_and_log_prob(self, sample_shape: torch.Size | tuple[int, ...] = torch.Size()) -> tuple[Tensor, Tensor]:
        """Detached action and its log-prob (score-function gradients to loc / scale only)."""
        with torch.no_grad():
            z = self._draw_z(sample_shape)
        return self._box(torch.tanh(z)), self._log_prob_z(z)

    def log_prob(self, value: Tensor) -> Tensor:
        """log pi(value): value (*s, *b, A) in the box -> (*s, *b)."""
        u = (value - self._center) / self._half
        bound = 1.0 - max(1e-6, 2.0 * torch.finfo(u.dtype).eps)
        return self._log_prob_z(torch.atanh(u.clamp(-bound, bound)))

    @property
    def deterministic_sample(self) -> Tensor:
        """Medoid candidate (*b, A): the component whose action minimises the summed distance to the others."""
        actions = self._box(torch.tanh(self.loc))
        with torch.no_grad():
            cost = (actions.unsqueeze(-2) - actions.unsqueeze(-3)).norm(dim=-1).sum(-1)
            index = cost.argmin(-1)
        index = index[..., None, None].expand(*index.shape, 1, actions.shape[-1])
        return actions.gather(-2, index).squeeze(-2)
