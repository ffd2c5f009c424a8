"""Non-learned robot policies as TensorDictModules (ORCA, social force, straight line)."""
from __future__ import annotations

from navidiff.policies.factory import (
    POLICY_BUILDERS,
    make_orca_policy,
    make_policy,
    make_social_force_policy,
    make_straight_line_policy,
)
from navidiff.policies.linear import make_linear_policy, straight_to_goal
from navidiff.policies.orca import OrcaRobot, orca_robot_action, orca_robot_inputs
from navidiff.policies.social_force import SocialForceRobot, sf_robot_action

__all__ = [
    "POLICY_BUILDERS",
    "OrcaRobot",
    "SocialForceRobot",
    "make_linear_policy",
    "make_orca_policy",
    "make_policy",
    "make_social_force_policy",
    "make_straight_line_policy",
    "orca_robot_action",
    "orca_robot_inputs",
    "sf_robot_action",
    "straight_to_goal",
]
