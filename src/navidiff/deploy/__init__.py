"""Deployable policies: a trained actor wrapped to act from a bare env's world-frame observation, the
`Planner` on live detections, and export of the policy for use without Hydra (docs/deploy.md)."""
from __future__ import annotations

from navidiff.deploy.export import ExportedPolicy, ExportError, PolicyCore, export_policy, load_exported
from navidiff.deploy.planner import NearestNeighbourTracker, Planner, PlannerSettings, SlotAssigner, reads_preference
from navidiff.deploy.policy import DeployPolicy, ObservationHistory, deploy_policy_of, make_deploy_policy

__all__ = [
    "DeployPolicy", "ExportError", "ExportedPolicy", "NearestNeighbourTracker", "ObservationHistory", "Planner",
    "PlannerSettings", "PolicyCore", "SlotAssigner", "deploy_policy_of", "export_policy", "load_exported",
    "make_deploy_policy", "reads_preference",
]
