"""Learned models: crowd encoders, policy / value heads and their config builders (docs/models.md)."""
from __future__ import annotations

from navidiff.models.encoder import AttentionBlock, MLPEncoder, SpatialTemporalEncoder
from navidiff.models.factory import (
    build,
    encoder_in_keys,
    make_actor,
    make_critic,
    make_encoder,
    make_gaussian_actor,
    make_mlp_encoder,
    make_star_encoder,
    make_value_critic,
    observation_sizes,
)
from navidiff.models.heads import BoxTanhNormal, GaussianHead, ValueNet

__all__ = [
    "AttentionBlock",
    "BoxTanhNormal",
    "GaussianHead",
    "MLPEncoder",
    "SpatialTemporalEncoder",
    "ValueNet",
    "build",
    "encoder_in_keys",
    "make_actor",
    "make_critic",
    "make_encoder",
    "make_gaussian_actor",
    "make_mlp_encoder",
    "make_star_encoder",
    "make_value_critic",
    "observation_sizes",
]
