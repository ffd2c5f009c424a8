# ORCA robot: CrowdNav's ORCA robot policy on navidiff.sim.orca.orca_step (docs/policies.md).
# time_step and the robot (radius, v_pref, kinematics) come from the env at instantiation:
#   hydra.utils.instantiate(cfg.policy, env_cfg=cfg.env)  or  make_policy(cfg.policy, cfg.env)
_target_: navidiff.policies.factory.make_orca_policy  # builder returning the TensorDictModule
name: orca  # dispatch key of navidiff.policies.make_policy
safety_space: ${env.orca.safety_space}  # m, added to every ORCA radius (robot and neighbours); default: the env's (the humans') margin, as NaviSTAR's code gives its ORCA robot (env=navistar: 0.25, env=crowdnav: 0); 0.0 = CrowdNav's robot ORCA
radius_inflation: 0.01  # m, CrowdNav adds 0.01 to every radius given to RVO2
neighbor_dist: 10.0  # m, neighbours strictly closer (centre to centre) are considered; CrowdNav 10
max_neighbors: -1  # nearest neighbours considered, -1 = all (CrowdNav: 10)
time_horizon: 5.0  # s, horizon of the velocity obstacles; CrowdNav 5
backend: auto  # ORCA implementation: torch (reference) | numba (fused CPU kernel) | auto (numba on CPU, torch on GPU)
use_preference: false  # true: read the episode's preference: the social distance d sets the margin (each radius + max(d/2, safety_space)), the speed fraction the max speed; ORCA has no passing side
