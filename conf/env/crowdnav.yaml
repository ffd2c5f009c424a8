# CrowdNav setting (vita-epfl/CrowdNav crowd_nav/configs/env.config + crowd_sim/envs/policy/orca.py).
# Use with reward=crowdnav for the full CrowdNav setting. Differences that remain: CrowdNav puts the
# robot at (0, -R) -> (0, R) and counts a timeout at time_limit - 1 s; navidiff draws the robot angle.
time_step: 0.25  # s, CrowdNav [env] time_step
time_limit: 25.0  # s, CrowdNav [env] time_limit
num_humans: 5  # CrowdNav [sim] human_num
num_static: 0  # CrowdNav has no static obstacles in circle crossing
scenario: circle_crossing  # CrowdNav [sim] train_val_sim / test_sim
circle_radius: 4.0  # m, CrowdNav [sim] circle_radius
square_width: 10.0  # m, CrowdNav [sim] square_width
start_noise: 0.5  # m, CrowdNav noise (random - 0.5) * v_pref with v_pref 1
placement_clearance: 0.2  # m, CrowdNav rejects starts closer than r_i + r_j + discomfort_dist (0.2)
max_placement_rounds: 200  # CrowdNav retries forever; navidiff bounds the rejection sampler
human_radius: 0.3  # m, CrowdNav [humans] radius
human_v_pref: 1.0  # m/s, CrowdNav [humans] v_pref
randomize_attributes: false  # CrowdNav [env] randomize_attributes
v_pref_range: [0.5, 1.5]  # m/s, CrowdNav Agent.sample_random_attributes: U(0.5, 1.5)
radius_range: [0.3, 0.5]  # m, CrowdNav Agent.sample_random_attributes: U(0.3, 0.5)
human_policy: orca  # CrowdNav [humans] policy
goal_change_interval: 5.0  # s, unused here: CrowdNav humans never change goals (probabilities below are 0)
goal_change_prob: 0.0  # CrowdNav humans keep their goal
end_goal_change_prob: 0.0  # CrowdNav humans stay at their goal
collision_check: swept  # CrowdNav checks the closest approach over the step (point_to_segment_dist)
orca:  # CrowdNav ORCA policy (orca.py)
  neighbor_dist: 10.0  # m, CrowdNav neighbor_dist
  max_neighbors: 10  # CrowdNav max_neighbors
  time_horizon: 5.0  # s, CrowdNav time_horizon
  time_horizon_obst: 5.0  # s, CrowdNav time_horizon_obst
  safety_space: 0.0  # m, CrowdNav safety_space
  radius_inflation: 0.01  # m, CrowdNav radius + 0.01 + safety_space
  backend: auto  # torch (reference) | numba (fused CPU kernel, same numbers to float rounding) | auto: numba on CPU, torch on GPU
sf:  # social force parameters (unused with orca), DSRNN values
  A: 2.0  # interaction strength
  B: 1.0  # m, interaction range
  KI: 1.0  # relaxation gain towards the preferred velocity
robot:  # CrowdNav [robot]
  radius: 0.3  # m, CrowdNav [robot] radius
  v_pref: 1.0  # m/s, CrowdNav [robot] v_pref
  kinematics: holonomic  # CrowdNav policy.config default kinematics
  max_angular_speed: 3.141592653589793  # rad/s, unicycle only
  visible: false  # CrowdNav [robot] visible
  goal: null  # [x, y] m: one fixed goal for every episode (navidiff; null: CrowdNav's antipode of the start)
replay:  # recorded-crowd replay, used only with human_policy=replay (docs/replay.md); CrowdNav has none
  scene: zara1  # envs/replay/<scene>.yaml: eth | hotel | univ | zara1 | zara2
  data_dir: ../shared/data/ethucy  # ETH/UCY folder; a relative path resolves against the repo root, not the CWD
preference:  # per-episode human preferences, observed as `preference` (part of the condition I_C, docs/models.md)
  social_distance_range: [0.25, 0.25]  # m, U(lo, hi) preferred robot-human gap (0.25 = reward.discomfort_dist)
  sides: [0]  # passing side drawn uniformly from this list: -1 left, 0 none, +1 right
  speed_fraction_range: [1.0, 1.0]  # U(lo, hi) fraction of v_pref the person wants the robot to keep (<= 1)
