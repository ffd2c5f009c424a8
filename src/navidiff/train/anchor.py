"""The actor anchor of fine-tuning (issue 15, scope 3): SAC's actor kept near the pre-trained policy.

`PolicyAnchor` holds a frozen copy of the pre-trained actor. `label` writes, on every collected batch,
that copy's component locations into ``anchor_loc`` (the frames then carry them through the replay
buffer); `loss` adds to the actor's loss ``coeff * D`` with

    D = mean over the minibatch (and the K mixture components) of || tanh(z) - tanh(z_pre) ||^2,

``z`` the current actor's pre-tanh location(s) (``loc`` (B, A) of the Gaussian actor, ``cand_actions``
(B, K, A) of the diffusion actor: components matched by index, which is how the LED initializer orders
them), so D is the squared distance of the two policies' component actions in normalised action units
(each dimension divided by half the box width; a holonomic 1 m/s box: m/s). The policies' scales are
left to SAC's temperature. This is TD3+BC's / Diffusion-QL's behaviour-cloning term with the
pre-trained policy as the behaviour.

Two ways to weigh it: a fixed ``coeff`` (``bound`` None), or a bound: ``sqrt(D) <= bound`` kept by dual
ascent on ``log coeff`` (``loss_coeff = log_coeff * (bound^2 - D)``, Adam at ``lr``, clamped to
``[COEFF_MIN, COEFF_MAX]``), the way SAC tunes its temperature. ``coeff`` is then the starting weight. Dual
ascent alone lags: while the bound is slack the weight falls step after step, and when the actor then drifts
past the bound it takes as many steps (and Adam's momentum) to climb back. So the weight applied to a
minibatch adds a proportional term, ``exp(log coeff + kp * max(0, D / bound^2 - 1))``: a PI controller of the
Lagrange multiplier (Stooke, Achiam and Abbeel 2020, "Responsive safety in RL by PID Lagrangian methods"),
which answers a violation in the same minibatch; ``kp = 0`` is plain dual ascent.
"""
from __future__ import annotations

import copy
import math
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor

from navidiff import keys

__all__ = ["COEFF_MAX", "COEFF_MIN", "PolicyAnchor", "component_actions"]

COEFF_MIN, COEFF_MAX = 1.0e-3, 1.0e4  # the dual variable's clamp (a bound never reached cannot run it away)


def component_actions(actor: TensorDictModule, td: TensorDictBase) -> Tensor:
    """The normalised component actions ``tanh(z)`` of ``actor`` on ``td``: (B, K, A) for a mixture actor
    (``cand_actions``), (B, A) for a Gaussian one (``loc``). Runs the actor's network, not its sampler."""
    out = actor.get_dist_params(td.copy())
    z = out.get(keys.CAND_ACTIONS) if keys.CAND_ACTIONS in out.keys() else out.get(keys.LOC)
    return torch.tanh(z)


class PolicyAnchor:
    """Anchor of a fine-tuned actor to its pre-trained copy: batch -> ``anchor_loc``; minibatch -> loss.

    ``actor`` is the live (trained) actor, ``pretrained`` the policy it is anchored to (copied and frozen).
    ``label(batch)``: batch (*b) -> batch with ``anchor_loc`` (*b, [K,] A), the frozen copy's
    `component_actions`. ``loss(sample)``: sample (n,) with ``anchor_loc`` -> ``(loss_anchor,
    loss_anchor_coeff or None, stats)``; stats: ``anchor_rms`` = sqrt(D), ``anchor_coeff``.
    """

    def __init__(self, actor: TensorDictModule, pretrained: TensorDictModule, coeff: float, bound: float | None = None,
                 lr: float = 0.05, kp: float = 0.0) -> None:
        self.actor = actor
        self.kp = float(kp)
        self.frozen = copy.deepcopy(pretrained).requires_grad_(False).eval()
        self.bound = None if bound is None else float(bound)
        self.log_coeff = torch.tensor(math.log(float(coeff)), requires_grad=self.bound is not None)
        self.optim = torch.optim.Adam([self.log_coeff], lr=float(lr)) if self.bound is not None else None

    @property
    def coeff(self) -> float:
        return float(self.log_coeff.detach().exp())

    @torch.no_grad()
    def label(self, batch: TensorDictBase) -> TensorDictBase:
        batch.set(keys.ANCHOR_LOC, component_actions(self.frozen, batch))
        return batch

    def loss(self, sample: TensorDictBase) -> tuple[Tensor, Tensor | None, dict[str, float]]:
        dev = (component_actions(self.actor, sample) - sample.get(keys.ANCHOR_LOC)).pow(2).sum(-1).mean()
        log_coeff = self.log_coeff.detach()
        if self.bound is not None and self.kp > 0:  # the proportional term: the violation of this minibatch
            log_coeff = (log_coeff + self.kp * (dev.detach() / self.bound ** 2 - 1).clamp_min(0)).clamp_max(
                math.log(COEFF_MAX))
        coeff = log_coeff.exp()
        loss_coeff = None if self.bound is None else self.log_coeff * (self.bound ** 2 - dev.detach())
        return coeff * dev, loss_coeff, {"anchor_rms": float(dev.detach().sqrt()), "anchor_coeff": float(coeff)}

    def step(self, loss_coeff: Tensor | None) -> None:
        """One dual-ascent step on ``log coeff`` (bound mode; no-op with a fixed coefficient)."""
        if self.optim is None or loss_coeff is None:
            return
        self.optim.zero_grad(set_to_none=True)
        loss_coeff.backward()
        self.optim.step()
        with torch.no_grad():
            self.log_coeff.clamp_(math.log(COEFF_MIN), math.log(COEFF_MAX))

    def state_dict(self) -> dict[str, Any]:
        return {"log_coeff": self.log_coeff.detach().clone(),
                "optim": self.optim.state_dict() if self.optim is not None else None}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.log_coeff.copy_(state["log_coeff"])
        if self.optim is not None and state.get("optim") is not None:
            self.optim.load_state_dict(state["optim"])
