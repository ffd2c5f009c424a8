# CADRL (Chen et al. 2017) state encoder: one MLP on [robot_rc, nearest human's agents_rc + is_static], newest frame.
# Only the nearest real, non-static agent is seen; without one a learned "empty" agent vector takes its place.
# agent_feat: robot row and the nearest agent's row = robot_feat, other rows 0 (docs/baselines.md).
# CrowdNav's CADRL value network is 150-100-100 (then the scalar value); defaults are CPU-sized.
_target_: navidiff.models.baselines.make_cadrl_encoder  # builder returning the CADRLEncoder
d_model: 32  # width of robot_feat (the pair embedding) and of the agent_feat rows
hidden: [64, 64]  # hidden widths of the pair MLP (CrowdNav: [150, 100, 100])
include_static: false  # true: static obstacles may be the nearest agent too (CADRL itself only sees other agents)
