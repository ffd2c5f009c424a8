"""Non-learned robot policies as TensorDictModules."""
from __future__ import annotations

from navidiff.policies.linear import make_linear_policy, straight_to_goal

__all__ = ["make_linear_policy", "straight_to_goal"]
