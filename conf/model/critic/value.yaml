# State-value critic V(s) (same encoder config as the actor's), its own encoder instance or the actor's.
# make_critic(cfg.model, env, actor) builds it; writes state_value (B, 1).
_target_: navidiff.models.factory.make_value_critic  # builder returning the critic module
hidden: [256, 256]  # hidden widths of the value MLP on robot_feat
activation: tanh  # hidden activation of the value MLP: tanh, relu, elu, silu
reads_preference: false  # true: the value MLP reads [robot_feat, preference], so V can judge the preference terms of the reward; true in experiment=navidiff (measured on Table P: docs/models.md)
share_encoder: false  # false: its own encoder (model_design.md section 2.3); true: the value MLP reads the actor's robot_feat, one encoder trained by both losses (NaviSTAR's PPO actor-critic base; docs/training.md § Speed)
