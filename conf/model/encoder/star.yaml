# Spatial-temporal transformer encoder (NaviSTAR-style, model_design.md section 2.3; docs/models.md).
# Sizes (agents, feature widths, history T) come from the env at instantiation:
#   make_encoder(cfg.model.encoder, n_agents, robot_dim, agent_dim, history)
# Defaults are CPU-sized (design: d 128, 8 heads, FFN 512-1024, 2-3 layers per block): at B=1024,
# T=6, 10 humans, 1 thread one forward costs ~0.2 s (fwd+bwd ~0.55 s); d 128 / 8 heads / FFN 512 /
# 2 temporal layers costs ~1 s (fwd+bwd ~3.3 s).
_target_: navidiff.models.factory.make_star_encoder  # builder returning the SpatialTemporalEncoder
d_model: 64  # token width d (= width of agent_feat / robot_feat); must be divisible by heads
heads: 4  # attention heads of every block (CPU cost grows ~linearly with heads at these sizes)
ffn: 256  # hidden width of each block's ReLU feed-forward layer
spatial_layers: 2  # layers of the spatial block (per frame, over the N+1 agent tokens)
temporal_layers: 1  # layers of the causal temporal block (per agent, over the T frames)
fusion_layers: 1  # layers of the fusion block (over the 2(N+1) tokens {Y_S, Y_T} of the last frame)
stacked: false  # true: temporal block runs on the spatial outputs of every frame (NaviSTAR order, ~2x cost); false: parallel branches
