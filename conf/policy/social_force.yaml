# Social-force robot: CrowdNav_DSRNN's SOCIAL_FORCE policy on navidiff.sim.social_force.sf_step
# (docs/policies.md). time_step and the robot come from the env at instantiation:
#   hydra.utils.instantiate(cfg.policy, env_cfg=cfg.env)  or  make_policy(cfg.policy, cfg.env)
_target_: navidiff.policies.factory.make_social_force_policy  # builder returning the TensorDictModule
name: social_force  # dispatch key of navidiff.policies.make_policy
A: 2.0  # interaction strength of the repulsion A exp((r + r_j - d) / B); DSRNN 2
B: 1.0  # m, interaction range of the repulsion; DSRNN 1
KI: 1.0  # 1/s, relaxation gain towards v_pref * (unit vector to the goal); DSRNN 1
use_preference: false  # true: read the episode's preference: the speed fraction scales the desired speed and cap; distance and side have no meaning for social force
