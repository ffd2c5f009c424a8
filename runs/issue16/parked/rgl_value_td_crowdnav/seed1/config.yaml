env:
  time_step: 0.25
  time_limit: 25.0
  num_humans: 5
  num_static: 0
  scenario: circle_crossing
  circle_radius: 4.0
  square_width: 10.0
  start_noise: 0.5
  placement_clearance: 0.2
  max_placement_rounds: 200
  human_radius: 0.3
  human_v_pref: 1.0
  randomize_attributes: false
  v_pref_range:
  - 0.5
  - 1.5
  radius_range:
  - 0.3
  - 0.5
  human_policy: orca
  goal_change_interval: 5.0
  goal_change_prob: 0.0
  end_goal_change_prob: 0.0
  collision_check: swept
  orca:
    neighbor_dist: 10.0
    max_neighbors: 10
    time_horizon: 5.0
    time_horizon_obst: 5.0
    safety_space: 0.0
    radius_inflation: 0.01
    backend: auto
  sf:
    A: 2.0
    B: 1.0
    KI: 1.0
  robot:
    radius: 0.3
    v_pref: 1.0
    kinematics: holonomic
    max_angular_speed: 3.141592653589793
    visible: false
    goal: null
  replay:
    scene: zara1
    data_dir: ../shared/data/ethucy
  preference:
    social_distance_range:
    - 0.25
    - 0.25
    sides:
    - 0
    speed_fraction_range:
    - 1.0
    - 1.0
  reward:
    name: crowdnav
    success_reward: 1.0
    collision_penalty: -0.25
    discomfort_dist: 0.2
    discomfort_scale: 0.5
    progress_scale: 0.0
policy:
  _target_: navidiff.policies.factory.make_straight_line_policy
  name: linear
model:
  encoder:
    _target_: navidiff.models.baselines.make_rgl_encoder
    d_model: 32
    hidden: 64
    layers: 2
    skip: true
  actor:
    _target_: navidiff.models.factory.make_gaussian_actor
    hidden:
    - 256
    - 256
    activation: tanh
    state_dependent_scale: true
    init_scale: 1.0
    min_scale: 0.01
    max_scale: null
    loc_bound: 3.0
    default_interaction_type: deterministic
    side_mirror: false
    canonical_side: 1
  ph:
    _target_: navidiff.models.factory.make_no_ph
  critic:
    _target_: navidiff.models.factory.make_value_critic
    hidden:
    - 256
    - 256
    activation: tanh
    reads_preference: false
    share_encoder: false
algo:
  _target_: navidiff.objectives.value.make_value_optimizer
  name: value
  num_envs: 25
  il_episodes: 2000
  il_num_envs: 100
  il_epochs: 50
  il_learning_rate: 0.001
  il_safety_space: 0.15
  train_episodes: 10000
  sample_episodes: 1
  train_batches: 100
  batch_size: 100
  rl_learning_rate: 0.001
  optimizer: adam
  momentum: 0.9
  capacity: 100000
  target_update_interval: 1000
  epsilon_start: 0.5
  epsilon_end: 0.1
  epsilon_decay: 4000
  gamma: 0.9
  pair_pooling: nearest
  train_humans: null
  value_hidden:
  - 150
  - 100
  - 100
  rl_target: td
  store_timeouts: false
  bootstrap_terminal: true
  val_episodes: 100
  best_by: success
  best_success_tolerance: 0.01
  test_policy: null
logger:
  _target_: navidiff.train.logging.make_logger
  csv: true
  wandb: false
language:
  _target_: navidiff.language.backend.make_parser
  backend: rules
  places: conf/language/places.yaml
  v_pref: 1.0
  max_goal_distance: 100.0
  chat:
    url: null
    model: null
    timeout: 10.0
    api_key_env: null
seed: 1
device: cpu
dtype: float32
batch_size: 1
threads: 1
history: 0
demo_episodes: 16
checkpoint: null
command: null
navigate:
  episodes: 100
  gif: true
eval:
  episodes: 500
  batch_size: null
  humans:
  - 5
  discomfort_dist: 0.25
  gamma: 0.99
  bootstrap: 1000
  bootstrap_seed: 0
  render_episodes:
  - 0
  gif: false
  test_preference:
  - 0.25
  - 0
  - 1.0
  allow_config_mismatch: false
  speed_cap: null
  select: null
  preferences: default
  preference_grid:
    humans:
    - 10
    social_distance:
    - 0.2
    - 0.4
    - 0.6
    sides:
    - -1
    - 0
    - 1
    speed_fraction:
    - 0.6
    - 0.8
    - 1.0
    default_distance: 0.25
output_dir: outputs/issue16
action_frame: robot
speed_cap: none
select:
  mode: none
  horizon: 3.0
  rotations:
  - -1.2
  - -0.9
  - -0.6
  - -0.3
  - 0.3
  - 0.6
  - 0.9
  - 1.2
  scales:
  - 1.0
  side_radius: 2.0
  w_side: 1.0
  w_gap: 2.0
  w_collision: 10.0
  w_deviation: 0.01
side_habit_episodes: 0
experiment_name: rgl_value_td_crowdnav
run_dir: ${output_dir}/${experiment_name}/seed${seed}
train:
  resume: true
  init_from: null
  max_iterations: null
  checkpoint_every: 8
  eval_every: 40
  eval_episodes: 50
  final_eval: true
  test_policy: last
  progress: false
