"""Learned models: crowd encoders, port-Hamiltonian layer, leapfrog diffusion head, mixture policy,
policy / value heads and their config builders (docs/models.md)."""
from __future__ import annotations

from navidiff.models.baselines import (
    CADRLEncoder, DSRNNEncoder, RGLEncoder, SARLEncoder, make_cadrl_encoder, make_dsrnn_encoder, make_rgl_encoder,
    make_sarl_encoder,
)
from navidiff.models.condition import ConditionEncoder
from navidiff.models.diffusion import LeapfrogHead, LinearBetaSchedule
from navidiff.models.encoder import AttentionBlock, MLPEncoder, SpatialTemporalEncoder
from navidiff.models.factory import (
    build,
    encoder_in_keys,
    make_actor,
    make_critic,
    make_diffusion_actor,
    make_encoder,
    make_eps_aux_loss,
    make_gaussian_actor,
    make_mlp_encoder,
    make_no_ph,
    make_port_hamiltonian,
    make_star_encoder,
    make_value_critic,
    observation_sizes,
)
from navidiff.models.heads import BoxTanhNormal, GaussianHead, ValueNet
from navidiff.models.mixture import UniformTanhMixture
from navidiff.models.port_hamiltonian import PortHamiltonianLayer
from navidiff.models.stages import AnchoredGaussianHead, LeapfrogStage, PortHamiltonianStage, ScaleHead

__all__ = [
    "CADRLEncoder",
    "DSRNNEncoder",
    "RGLEncoder",
    "SARLEncoder",
    "make_cadrl_encoder",
    "make_dsrnn_encoder",
    "make_rgl_encoder",
    "make_sarl_encoder",
    "AnchoredGaussianHead",
    "AttentionBlock",
    "BoxTanhNormal",
    "ConditionEncoder",
    "GaussianHead",
    "LeapfrogHead",
    "LeapfrogStage",
    "LinearBetaSchedule",
    "MLPEncoder",
    "PortHamiltonianLayer",
    "PortHamiltonianStage",
    "ScaleHead",
    "SpatialTemporalEncoder",
    "UniformTanhMixture",
    "ValueNet",
    "build",
    "encoder_in_keys",
    "make_actor",
    "make_critic",
    "make_diffusion_actor",
    "make_encoder",
    "make_eps_aux_loss",
    "make_gaussian_actor",
    "make_mlp_encoder",
    "make_no_ph",
    "make_port_hamiltonian",
    "make_star_encoder",
    "make_value_critic",
    "observation_sizes",
]
