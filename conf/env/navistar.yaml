# NaviSTAR setting (design.md section 4): 20 m x 20 m open space, circle crossing R = 9 m, 10 ORCA humans.
time_step: 0.25  # s, control period; the action is held constant over a step
time_limit: 50.0  # s, episode truncation (200 steps); a timeout truncates, never terminates
num_humans: 10  # moving humans (Table I uses 5 / 10 / 15)
num_static: 0  # static obstacles: motionless humans placed uniformly in [-(R-1), R-1]^2
scenario: circle_crossing  # circle_crossing | square_crossing
circle_radius: 9.0  # m, R of the start circle (robot and humans); goals are the antipodes
square_width: 20.0  # m, side of the square_crossing area
start_noise: 0.5  # m, human start = R (cos a, sin a) + U(-noise, noise)^2
placement_clearance: 0.25  # m, starts/goals rejected if closer than r_i + r_j + clearance
max_placement_rounds: 200  # rounds of the bounded rejection sampler
human_radius: 0.3  # m, human radius (unless randomize_attributes)
human_v_pref: 1.0  # m/s, human preferred speed = ORCA max speed (unless randomize_attributes)
randomize_attributes: false  # draw each human's speed from v_pref_range and radius from radius_range
v_pref_range: [0.5, 1.5]  # m/s, U(lo, hi) preferred speed when randomize_attributes
radius_range: [0.3, 0.5]  # m, U(lo, hi) radius when randomize_attributes
human_policy: orca  # orca (RVO2-faithful) | sf (DSRNN social force)
goal_change_interval: 5.0  # s, every interval each human re-draws its goal with goal_change_prob
goal_change_prob: 0.5  # probability of a periodic goal change
end_goal_change_prob: 1.0  # probability of a new goal when a human reaches its goal
collision_check: swept  # swept: linear motion within the step; pre_step: NaviSTAR's check of the pre-step state
orca:  # ORCA parameters of the humans
  neighbor_dist: 10.0  # m, neighbours strictly closer than this are considered
  max_neighbors: -1  # -1 = all agents (CrowdNav / RVO2 default: 10)
  time_horizon: 5.0  # s, horizon of the velocity obstacles between agents
  time_horizon_obst: 5.0  # s, kept for RVO2 parity (no polygon obstacles)
  safety_space: 0.25  # m, added to each radius given to ORCA (CrowdNav: 0)
  radius_inflation: 0.01  # m, CrowdNav adds 0.01 to every ORCA radius
  backend: auto  # torch (reference) | numba (fused CPU kernel, same numbers to float rounding) | auto: numba on CPU, torch on GPU
sf:  # social force parameters (human_policy=sf), DSRNN values
  A: 2.0  # interaction strength
  B: 1.0  # m, interaction range
  KI: 1.0  # relaxation gain towards the preferred velocity
robot:  # the controlled robot
  radius: 0.3  # m
  v_pref: 1.0  # m/s, maximum speed; holonomic actions are norm-clipped to it
  kinematics: holonomic  # holonomic: action (vx, vy); unicycle: action (v, omega)
  max_angular_speed: 3.141592653589793  # rad/s, |omega| bound, unicycle only
  visible: false  # true: humans see and avoid the robot
  goal: null  # [x, y] m, world frame: one fixed goal for every episode (recipes/navigate.py sets a command's place; humans are not placed around it); null: the scenario's antipode of the start
replay:  # recorded-crowd replay, used only with human_policy=replay (conf/env/replay_*.yaml, docs/replay.md)
  scene: zara1  # envs/replay/<scene>.yaml: eth | hotel | univ | zara1 | zara2
  data_dir: ../shared/data/ethucy  # ETH/UCY folder; a relative path resolves against the repo root, not the CWD
preference:  # per-episode human preferences, observed as `preference` (part of the condition I_C, docs/models.md)
  social_distance_range: [0.25, 0.25]  # m, U(lo, hi) preferred robot-human gap (0.25 = reward.discomfort_dist)
  sides: [0]  # passing side drawn uniformly from this list: -1 left, 0 none, +1 right
  speed_fraction_range: [1.0, 1.0]  # U(lo, hi) fraction of v_pref the person wants the robot to keep (<= 1)
