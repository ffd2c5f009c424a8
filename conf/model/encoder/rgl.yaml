# RGL (Chen et al. 2020, relational graph learning) state encoder: robot and human node MLPs, learned relation
# matrix softmax(X W X^T) over real nodes, graph convolutions H' = ReLU(A H W); newest frame.
# agent_feat = node outputs (padded rows 0), robot_feat = the robot node (docs/baselines.md).
# RGL's sizes: X_dim 32 (node MLPs 64-32), 2 graph layers, skip connections (RelationalGraphLearning's
# configs/icra_benchmark/rgl.py; since 2026-12-24, docs/baselines.md: without them PPO collapsed or stalled on 2 of 3 seeds).
_target_: navidiff.models.baselines.make_rgl_encoder  # builder returning the RGLEncoder
d_model: 32  # node feature width X_dim = width of agent_feat / robot_feat (RGL: 32)
hidden: 64  # hidden width of the robot and human node MLPs (RGL: 64)
layers: 2  # graph-convolution layers (RGL: 2)
skip: true  # true: H' = ReLU(A H W) + H (RGL's code, gcn.skip_connection = True); false: H' = ReLU(A H W) (navidiff's default before 2026-12-24)
