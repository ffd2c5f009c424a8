# Straight-line robot: heads for its goal at v_pref, ignoring everyone (navidiff.policies.linear).
# time_step and the robot come from the env at instantiation:
#   hydra.utils.instantiate(cfg.policy, env_cfg=cfg.env)  or  make_policy(cfg.policy, cfg.env)
_target_: navidiff.policies.factory.make_straight_line_policy  # builder returning the TensorDictModule
name: linear  # dispatch key of navidiff.policies.make_policy
