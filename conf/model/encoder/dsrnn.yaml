# DS-RNN (Liu et al. 2021) state encoder over the history window: GRUs on the temporal edge (robot) and on each
# robot-human spatial edge, attention of the temporal edge over the spatial edges per frame (padded agents
# masked), node GRU on [robot embedding, attended edges]; history 0 runs one step (docs/baselines.md).
# robot_feat = final node GRU state, agent_feat rows = attention values of the last frame's edge states.
# CrowdNav_DSRNN's sizes: node RNN 128, edge RNNs 256, embeddings 64, attention 64; defaults are CPU-sized.
_target_: navidiff.models.baselines.make_dsrnn_encoder  # builder returning the DSRNNEncoder
d_model: 32  # node GRU state = width of robot_feat and of agent_feat rows (DS-RNN: 128)
edge_size: 32  # temporal and spatial edge GRU state width (DS-RNN: 256)
embed: 32  # width of the input embeddings of edges and node (DS-RNN: 64)
attention: 32  # width of the attention queries and keys (DS-RNN: 64)
