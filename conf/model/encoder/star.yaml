# Spatial-temporal transformer encoder (NaviSTAR-style, model_design.md section 2.3; docs/models.md).
# Sizes (agents, feature widths, history T) come from the env at instantiation:
#   make_encoder(cfg.model.encoder, n_agents, robot_dim, agent_dim, history)
# Defaults are CPU-sized (design: d 128, 8 heads, FFN 512-1024, 2-3 layers per block): with them
# experiment=navistar reaches 97.3 % mean success at 10 humans (5 seeds, 95.6-99.4) in ~9 CPU minutes. Larger sizes, B=1024, T=6,
# 10 humans, 1 thread, before the fast path: d 64 / 4 heads / FFN 256 / 2 spatial layers ~0.2 s a forward (fwd+bwd ~0.55 s); d 128 /
# 8 heads / FFN 512 / 2 temporal layers ~1 s (fwd+bwd ~3.3 s).
_target_: navidiff.models.factory.make_star_encoder  # builder returning the SpatialTemporalEncoder
d_model: 32  # token width d (= width of agent_feat / robot_feat); must be divisible by heads (NaviSTAR: 128)
heads: 2  # attention heads of every block (NaviSTAR: 8; CPU cost grows ~linearly with heads at these sizes)
ffn: 64  # hidden width of each block's ReLU feed-forward layer (NaviSTAR: 1024)
spatial_layers: 1  # layers of the spatial block (per frame, over the N+1 agent tokens; NaviSTAR: 2)
temporal_layers: 1  # layers of the causal temporal block (per agent, over the T frames)
fusion_layers: 1  # layers of the fusion block (over the 2(N+1) tokens {Y_S, Y_T} of the last frame)
stacked: false  # true: temporal block runs on the spatial outputs of every frame (NaviSTAR order, ~2x cost); false: parallel branches
fast: true  # robot-only last fusion layer for robot_feat consumers, transpose-free temporal attention (same numbers to float rounding); false: reference
