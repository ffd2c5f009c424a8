"""Helpers shared by the non-learned robot policies."""
from __future__ import annotations

import torch
from torch import Tensor


def clamp_to_action_box(vel: Tensor, robot_state: Tensor) -> Tensor:
    """Clamp a holonomic command to the env's action box ``[-v_pref, v_pref]^2``.

    The policies already keep ``|vel| <= v_pref``; this only guards against float rounding
    leaving the action spec. ``robot_state`` is (B, 9) with ``v_pref`` at index 7.
    """
    v_pref = robot_state[:, 7:8]
    return torch.maximum(torch.minimum(vel, v_pref), -v_pref)
