"""Evaluation: rollouts, metrics, figures."""
