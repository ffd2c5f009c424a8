"""Deployable policies: a trained actor wrapped to act from a bare env's world-frame observation."""
from __future__ import annotations

from navidiff.deploy.policy import DeployPolicy, ObservationHistory, make_deploy_policy

__all__ = ["DeployPolicy", "ObservationHistory", "make_deploy_policy"]
