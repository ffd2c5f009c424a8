"""`SideMirror`: an actor that reads every passing-side request as the same side (``model.actor.side_mirror``).

The robot-centric frame (+x to the goal) is symmetric under the reflection y -> -y, which swaps passing on the
left and passing on the right. `SideMirror` wraps an actor's parameter stages: an episode that asks for side -1
is reflected (the robot-centric observation's y components, the heading, and the request itself, which becomes
+1) before the stages and the action parameters they return are reflected back. So the networks only ever see
a request for side +1 (or none), and whatever passing habit they learn for it is, by construction, the habit
for side -1 in the mirrored world: following both sides is one habit, not a conditional behaviour.

Which side is canonical is ``canonical_side`` (+1 by default: side -1 rows are reflected). With -1 the side +1
rows are reflected instead, and the networks still read every request as +1: the same networks then serve each
request with the passing habit they had for the other one. The pipeline uses it after the PPO stage
(`navidiff.train.habit`): a habit formed on the wrong side is, by the symmetry, the right habit with the labels
swapped.

Exact: the action box is symmetric and tanh is odd, so reflecting the pre-tanh y of ``loc`` / ``cand_actions``
reflects the action distribution, and the log-prob of an action is the canonical distribution's log-prob of
its reflection (a reflection has |det| = 1). Every output is written in the env's frame except the features
(``robot_feat``, ``agent_feat``, ``cond``), which stay in the canonical frame they were computed in.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor

from navidiff import keys
from navidiff.envs.transforms import hist_key

__all__ = ["MIRRORED_INPUTS", "MIRRORED_OUTPUTS", "SideMirror", "check_canonical_side", "find_mirror", "mirror_sign",
           "reflect", "reflect_action", "reflect_inputs"]

SIDE_COLUMN = 1  # PREFERENCE (B, 3) = [social_distance, passing_side, speed_fraction]
# columns whose sign flips under y -> -y in the robot-centric frame (navidiff.envs.transforms.robot_centric)
_ROBOT_COLS = (2, 5, 7)  # robot_rc: theta, vy, sin(theta)
_AGENT_COLS = (1, 3)  # agents_rc: py, vy
MIRRORED_INPUTS = {keys.ROBOT_RC: _ROBOT_COLS, keys.AGENTS_RC: _AGENT_COLS, hist_key(keys.ROBOT_RC): _ROBOT_COLS,
                   hist_key(keys.AGENTS_RC): _AGENT_COLS, keys.PREFERENCE: (SIDE_COLUMN,)}
# action-like outputs: (..., 2) or (..., K, 2) with y last
MIRRORED_OUTPUTS = (keys.LOC, keys.CAND_ACTIONS, keys.LED_MU, keys.PH_ACTION, keys.PH_FORCE)
_WORLD_INPUTS = (keys.ROBOT_STATE, keys.AGENTS)  # world-frame keys: no reflection about the goal axis exists


def check_canonical_side(value: Any) -> float:
    """``actor.canonical_side`` as a float, +1 or -1; anything else raises naming the field."""
    if isinstance(value, bool) or value not in (1, -1):
        raise ValueError(f"actor.canonical_side={value!r}: must be 1 (side -1 requests run reflected) or -1 "
                         "(side +1 requests run reflected)")
    return float(value)


def mirror_sign(preference: Tensor, canonical_side: float = 1.0) -> Tensor:
    """(*b,) -1 where the preference asks for the side opposite ``canonical_side`` (the episode is reflected),
    +1 elsewhere (the canonical side and side 0)."""
    side = preference[..., SIDE_COLUMN] * canonical_side
    return torch.where(side < 0, -torch.ones_like(side), torch.ones_like(side))


def reflect(value: Tensor, sign: Tensor, cols: tuple[int, ...]) -> Tensor:
    """``value`` (*b, ..., F) with the columns ``cols`` multiplied by ``sign`` (*b,) (broadcast over the rest)."""
    s = sign.reshape(*sign.shape, *([1] * (value.dim() - sign.dim()))).to(value.dtype)
    factor = torch.ones(value.shape[-1], dtype=value.dtype, device=value.device)
    factor[list(cols)] = -1.0
    return torch.where(s < 0, value * factor, value)


def reflect_action(value: Tensor, sign: Tensor) -> Tensor:
    """An action-like ``value`` (*b, ..., 2) (y last; a unicycle's omega) reflected where ``sign`` (*b,) is -1."""
    return reflect(value, sign, (value.shape[-1] - 1,))


def reflect_inputs(values: Mapping[NestedKey, Tensor], sign: Tensor, canonical_side: float = 1.0
                   ) -> dict[NestedKey, Tensor]:
    """``values`` with each ``MIRRORED_INPUTS`` entry reflected where ``sign`` (*b,) is -1, the rest as given, and the
    request read as +1 (``side * sign * canonical_side``): the one reflection of the inputs that `SideMirror`, the
    exported `PolicyCore` and the tests share."""
    out = {k: reflect(v, sign, MIRRORED_INPUTS[k]) if k in MIRRORED_INPUTS else v for k, v in values.items()}
    if canonical_side != 1.0 and keys.PREFERENCE in out:
        out[keys.PREFERENCE] = reflect(out[keys.PREFERENCE], -torch.ones_like(sign), (SIDE_COLUMN,))
    return out


class SideMirror(TensorDictModuleBase):
    """Wraps an actor's parameter stages (a ``TensorDictSequential``): same in_keys (+ ``preference``) and
    out_keys, each side -1 row computed in the reflected frame (module docstring).

    in: the stages' keys (robot-centric ``robot_rc`` (*b, [T,] 9), ``agents_rc`` (*b, [T,] N, 7), masks,
    ``preference`` (*b, 3)); out: the stages' keys, ``MIRRORED_OUTPUTS`` reflected back.
    """

    canonical_side = 1.0  # the class default: a SideMirror pickled before the option reflects side -1 rows

    def __init__(self, module: TensorDictModuleBase, canonical_side: float = 1.0) -> None:
        super().__init__()
        self.canonical_side = check_canonical_side(canonical_side)
        bad = [k for k in module.in_keys if k in _WORLD_INPUTS]
        if bad:
            raise ValueError(f"actor.side_mirror=true: the actor reads world-frame keys {bad}, which have no "
                             "reflection about the goal axis")
        self.module = module
        self.in_keys = list(dict.fromkeys([*module.in_keys, keys.PREFERENCE]))
        self.out_keys = list(module.out_keys)

    def canonical(self, tensordict: TensorDictBase) -> tuple[TensorDictBase, Tensor]:
        """(a shallow copy of the inputs, side -1 rows reflected; the sign (*b,) to reflect outputs back)."""
        side = self.side()
        sign = mirror_sign(tensordict.get(keys.PREFERENCE), side)
        sub = tensordict.select(*self.in_keys, strict=False).clone(False)
        present = {k: sub.get(k) for k in MIRRORED_INPUTS if sub.get(k, None) is not None}
        sub.update(reflect_inputs(present, sign, side))
        return sub, sign

    def side(self) -> float:
        """The canonical side in use: this mirror's, or that of the mirror it follows (`follow`)."""
        source = self.__dict__.get("_follows")
        return float(source.side() if source is not None else self.canonical_side)

    def follow(self, other: "SideMirror") -> "SideMirror":
        """This mirror reads ``other``'s canonical side at every call (a shared-encoder critic follows its actor's;
        ``other`` is not a submodule: its parameters are not this module's)."""
        self.__dict__["_follows"] = other
        return self

    def forward(self, tensordict: TensorDictBase, *args: Any, **kwargs: Any) -> TensorDictBase:
        sub, sign = self.canonical(tensordict)
        out = self.module(sub)
        for key in self.out_keys:
            value = out.get(key)
            tensordict.set(key, reflect_action(value, sign) if key in MIRRORED_OUTPUTS else value)
        return tensordict


def find_mirror(module: torch.nn.Module) -> SideMirror | None:
    """The `SideMirror` inside ``module`` (an actor or a DeployPolicy), or None."""
    return next((m for m in module.modules() if isinstance(m, SideMirror)), None)
