"""Policy and value heads on the encoder's ``robot_feat``: TanhNormal Gaussian parameters, state value."""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchrl.modules import TanhNormal

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}
_GAIN = {"tanh": 5.0 / 3.0, "relu": math.sqrt(2.0), "elu": math.sqrt(2.0), "silu": math.sqrt(2.0)}


class DeterministicModes:
    """Mixin for distributions whose ``mode`` and ``median`` are their ``deterministic_sample``."""

    @property
    def mode(self) -> Tensor:
        return self.deterministic_sample

    @property
    def median(self) -> Tensor:
        return self.deterministic_sample


class BoxTanhNormal(DeterministicModes, TanhNormal):
    """`TanhNormal` squashed into a box, whose ``mode`` / ``median`` are ``deterministic_sample``.

    tanh and the affine map to ``[low, high]`` are monotone, so ``low + (high - low) (tanh(loc) + 1) / 2``
    is the exact per-dimension median; torchrl's `TanhNormal.mode` raises instead. With this class
    ``InteractionType.MODE``, ``MEDIAN`` and ``DETERMINISTIC`` all give that action.
    """


def make_mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: str, out_gain: float) -> nn.Sequential:
    """MLP with orthogonal init (hidden gain of the activation, ``out_gain`` on the last layer, zero biases)."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation={activation!r}: unknown; allowed: {sorted(ACTIVATIONS)}")
    layers: list[nn.Module] = []
    dims = [in_dim, *[int(h) for h in hidden]]
    for i, o in zip(dims[:-1], dims[1:]):
        layers += [nn.Linear(i, o), ACTIVATIONS[activation]()]
    layers.append(nn.Linear(dims[-1], out_dim))
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = out_gain if layer is layers[-1] else _GAIN[activation]
            nn.init.orthogonal_(layer.weight, gain=gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


def inv_softplus(y: float) -> float:
    """x with softplus(x) = y (y > 0)."""
    return y + math.log(-math.expm1(-y))


class ScaleMap(nn.Module):
    """raw (*b, A) -> pre-tanh scale: ``min + softplus(raw + b)``, or ``min + (max - min) sigmoid(raw + b)`` with a
    ``max_scale``; b is set so that raw = 0 gives ``init_scale``.

    Why a bound: torchrl's TanhNormal evaluates the log-prob of a stored action at most at atanh(1 - 1e-6)
    ~ 7.25 pre-tanh (float32), so draws beyond it are scored at the wrong point; with an unbounded scale
    PPO runs grew scales of 2-9 in part of the states (docs/training.md § Learning curves), where a
    large share of draws saturate, and the approximate KL of an update rose to 3-7.
    """

    def __init__(self, init_scale: float, min_scale: float, max_scale: float | None = None) -> None:
        super().__init__()
        if not 0 < min_scale < init_scale:
            raise ValueError(f"actor: min_scale={min_scale}, init_scale={init_scale}: need 0 < min_scale < init_scale")
        if max_scale is not None and not max_scale > init_scale:
            raise ValueError(f"actor.max_scale={max_scale}: must be > init_scale={init_scale}, or null (unbounded)")
        self.min_scale, self.max_scale = float(min_scale), None if max_scale is None else float(max_scale)
        if self.max_scale is None:
            self.bias = inv_softplus(init_scale - min_scale)
        else:
            u = (init_scale - min_scale) / (self.max_scale - min_scale)
            self.bias = math.log(u / (1.0 - u))

    def forward(self, raw: Tensor) -> Tensor:
        if self.max_scale is None:
            return self.min_scale + F.softplus(raw + self.bias)
        return self.min_scale + (self.max_scale - self.min_scale) * torch.sigmoid(raw + self.bias)


class GaussianHead(nn.Module):
    """``robot_feat`` (*b, d) -> ``loc`` (*b, A), ``scale`` (*b, A), pre-tanh parameters of `BoxTanhNormal`.

    ``loc = loc_bound * tanh(mlp_loc / loc_bound)``: bounding the pre-tanh location keeps actions
    away from tanh saturation, where the log-prob recomputed from a stored action (PPO) drifts from
    the one of the draw. ``scale = ScaleMap(init_scale, min_scale, max_scale)(raw)``; raw is an MLP output
    (``state_dependent_scale``) or a learned (A,) parameter.
    """

    def __init__(
        self,
        feat_dim: int,
        action_dim: int = 2,
        hidden: Sequence[int] = (256, 256),
        activation: str = "tanh",
        state_dependent_scale: bool = True,
        init_scale: float = 1.0,
        min_scale: float = 0.01,
        loc_bound: float = 3.0,
        max_scale: float | None = None,
    ) -> None:
        super().__init__()
        if not loc_bound > 0:
            raise ValueError(f"actor.loc_bound={loc_bound}: must be > 0")
        self.action_dim, self.state_dependent_scale = action_dim, bool(state_dependent_scale)
        self.loc_bound = float(loc_bound)
        self.scale_map = ScaleMap(init_scale, min_scale, max_scale)
        out = 2 * action_dim if self.state_dependent_scale else action_dim
        self.mlp = make_mlp(feat_dim, hidden, out, activation, out_gain=0.01)
        self.raw_scale = None if self.state_dependent_scale else nn.Parameter(torch.zeros(action_dim))

    def forward(self, robot_feat: Tensor, anchor: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """robot_feat (*b, d) [, anchor (*b, A) pre-tanh offset of the location] -> loc (*b, A), scale (*b, A)."""
        out = self.mlp(robot_feat)
        raw_loc = out[..., : self.action_dim]
        raw_scale = out[..., self.action_dim :] if self.raw_scale is None else self.raw_scale.expand_as(raw_loc)
        if anchor is not None:
            raw_loc = raw_loc + anchor
        loc = self.loc_bound * torch.tanh(raw_loc / self.loc_bound)
        return loc, self.scale_map(raw_scale)


def with_extra(x: Tensor, extra: Sequence[Tensor]) -> Tensor:
    """``[x, *extra]`` along the last dim in ``x``'s dtype (``x`` itself when there is no extra input)."""
    return torch.cat([x, *(e.to(x.dtype) for e in extra)], dim=-1) if extra else x


class ValueNet(nn.Module):
    """Own encoder + MLP: observation [, extra (*b, extra_dim)] -> ``state_value`` (*b, 1) (the critic of
    `make_critic`; ``extra`` is e.g. the preference I_C, concatenated to ``robot_feat``)."""

    def __init__(
        self, encoder: nn.Module, feat_dim: int, hidden: Sequence[int] = (256, 256), activation: str = "tanh",
        extra_dim: int = 0,
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.mlp = make_mlp(feat_dim + extra_dim, hidden, 1, activation, out_gain=1.0)

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor, *extra: Tensor) -> Tensor:
        """Encoder inputs (see `navidiff.models.encoder`) [, extra] -> value (*b, 1)."""
        return self.mlp(with_extra(robot_features(self.encoder, robot, agents, mask, is_static), extra))


class ConcatMLP(nn.Module):
    """``mlp([x, *extra])``: the value head on ``robot_feat`` [and ``preference``] of a shared-encoder critic."""

    def __init__(self, mlp: nn.Module) -> None:
        super().__init__()
        self.mlp = mlp

    def forward(self, x: Tensor, *extra: Tensor) -> Tensor:
        return self.mlp(with_extra(x, extra))


class RobotFeatures(nn.Module):
    """An encoder's ``robot_feat`` (*b, d) alone, for actors whose heads read no other agent's row."""

    def __init__(self, encoder: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.d_model = encoder.d_model

    def forward(self, robot: Tensor, agents: Tensor, mask: Tensor, is_static: Tensor) -> Tensor:
        return robot_features(self.encoder, robot, agents, mask, is_static)


def robot_features(encoder: nn.Module, *obs: Tensor) -> Tensor:
    """``encoder.robot_features(*obs)`` where the encoder has that cheaper path, else ``encoder(*obs)[1]``."""
    fn = getattr(encoder, "robot_features", None)
    return fn(*obs) if fn is not None else encoder(*obs)[1]
