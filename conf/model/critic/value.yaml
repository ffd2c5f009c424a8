# State-value critic V(s) with its own encoder instance (same encoder config as the actor's).
# make_critic(cfg.model, env) builds it; writes state_value (B, 1).
_target_: navidiff.models.factory.make_value_critic  # builder returning the ValueOperator
hidden: [256, 256]  # hidden widths of the value MLP on robot_feat
activation: tanh  # hidden activation of the value MLP: tanh, relu, elu, silu
