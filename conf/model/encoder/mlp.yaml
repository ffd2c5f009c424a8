# Deep-set MLP encoder on the current frame: per-agent MLP, masked mean + max pooling, robot MLP.
# Fast (~8 ms per forward at B=1024, 10 humans, 1 thread); for tests, the demo and baselines.
# Works with history 0 (flat keys) and history T > 0 (reads the last frame of the window).
_target_: navidiff.models.factory.make_mlp_encoder  # builder returning the MLPEncoder
d_model: 64  # width of the per-agent embeddings and of robot_feat
hidden: 128  # hidden width of the robot and per-agent MLPs
