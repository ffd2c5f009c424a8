# SARL (Chen et al. 2019, CrowdNav) state encoder: robot-human pair MLPs, attention with the mean pair embedding
# as global state, attention-weighted crowd feature, final MLP on [robot_rc, crowd feature]; newest frame.
# agent_feat rows = h_i = mlp2(e_i) (padded 0), robot row = robot_feat (docs/baselines.md).
# CrowdNav's sizes: mlp1 150-100, mlp2 100-50, attention 100-100-1, mlp3 150-100-100-1 (a value);
# the CrowdNav network is sarl.d_model=50 sarl.mlp1=[150,100] sarl.mlp2=[100] sarl.attention=[100,100]
# sarl.mlp3=[150,100,100] here (mlp3 then ends in d_model instead of the value). Defaults are CPU-sized.
_target_: navidiff.models.baselines.make_sarl_encoder  # builder returning the SARLEncoder
d_model: 32  # width of h_i (mlp2's output) and of robot_feat (mlp3's output) (CrowdNav: 50)
mlp1: [64, 64]  # widths of the pair-embedding MLP, ReLU output e_i (CrowdNav: [150, 100])
mlp2: [64]  # hidden widths of e_i -> h_i, output d_model (CrowdNav: [100], output 50)
attention: [64, 64]  # hidden widths of [e_i, mean e] -> score, output 1 (CrowdNav: [100, 100])
mlp3: [64, 64]  # hidden widths of [robot_rc, crowd] -> robot_feat, output d_model (CrowdNav: [150, 100, 100])
