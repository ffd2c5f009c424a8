env:
  time_step: 0.25
  time_limit: 50.0
  num_humans: 10
  num_static: 0
  scenario: circle_crossing
  circle_radius: 9.0
  square_width: 20.0
  start_noise: 0.5
  placement_clearance: 0.25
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
  goal_change_prob: 0.5
  end_goal_change_prob: 1.0
  collision_check: swept
  orca:
    neighbor_dist: 10.0
    max_neighbors: -1
    time_horizon: 5.0
    time_horizon_obst: 5.0
    safety_space: 0.25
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
    - 0.2
    - 0.6
    sides:
    - -1
    - 0
    - 1
    speed_fraction_range:
    - 0.6
    - 1.0
  reward:
    name: navistar
    success_reward: 10.0
    collision_penalty: -20.0
    discomfort_dist: 0.25
    discomfort_scale: 10.0
    progress_scale: 2.0
preference_reward:
  w_dist: 10.0
  w_speed: 1.0
  w_side: 1.0
  side_radius: 1.5
policy:
  _target_: navidiff.policies.factory.make_straight_line_policy
  name: linear
model:
  encoder:
    _target_: navidiff.models.factory.make_star_encoder
    d_model: 32
    heads: 2
    ffn: 64
    spatial_layers: 1
    temporal_layers: 1
    fusion_layers: 1
    stacked: false
    fast: true
  actor:
    _target_: navidiff.models.factory.make_diffusion_actor
    candidates: 20
    steps: 100
    beta_start: 0.0001
    beta_end: 0.05
    leap: 5
    hidden: 128
    time_embed: 16
    noise_scale: 0.0
    cond_width: 16
    scale_hidden:
    - 64
    init_scale: 0.5
    min_scale: 0.01
    max_scale: null
    eps_loss_coeff: 1.0
    default_interaction_type: deterministic
    init_reads_cond: true
    side_mirror: true
    canonical_side: 1
    pref_norm: false
  ph:
    _target_: navidiff.models.factory.make_port_hamiltonian
    hidden: 64
    barrier_length: 0.3
    force_scale: 10.0
    r0: 0.0
    debug: false
    fast: true
    side_force: 0.0
    side_length: 0.3
    side_radius: 3.0
  critic:
    _target_: navidiff.models.factory.make_value_critic
    hidden:
    - 64
    - 64
    activation: tanh
    reads_preference: true
    share_encoder: true
algo:
  _target_: navidiff.objectives.ppo.make_ppo_loss
  name: rlhf_ppo
  num_envs: 64
  rollout_steps: 25
  total_frames: 128000
  epochs: 5
  minibatches: 2
  clip_epsilon: 0.2
  gamma: 0.99
  lmbda: 0.95
  critic_coeff: 0.25
  entropy_coeff: 0.0
  loss_critic_type: l2
  normalize_advantage: true
  clip_value: 0.2
  lr: 0.0003
  adam_eps: 1.0e-05
  target_kl: null
  max_grad_norm: 0.5
  anneal_lr: true
  value_pass: one
  train_reward: env
  train_reward_weights:
    w_dist: null
    w_speed: null
    w_side: null
    side_radius: null
    w_pass: null
  segment_length: 20
  segment_tail_pad: 0
  seed_frames: 3200
  num_interact: 6400
  queries_per_round: 100
  max_feedback: 300
  query_selection: disagreement
  candidate_factor: 10
  learned_reward: residual
  teacher: oracle
  label_store: ${run_dir}/labels.sqlite
  human_wait_s: 0.0
  episode_fifo: 200
  reward_members: 3
  reward_k_nearest: 5
  reward_epochs: 200
  reward_batch: 128
  reward_lr: 0.01
  reward_inputs: compliance
  reward_net: linear
  reward_target_acc: 1.0
  reward_patience: 30
  reward_select: loss
  init_from: null
  init_optimizer: false
  critic_warmup_frames: 0
  val_episodes: 500
  best_by: trained
  best_success_tolerance: 0.01
  test_policy: best
  q_reads_preference: true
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
seed: 4
device: cpu
dtype: float32
batch_size: 1
threads: 1
history: 6
demo_episodes: 16
checkpoint: outputs/table1_converged/navidiff/seed4/policy_best.pt
command: null
navigate:
  episodes: 100
  gif: true
eval:
  episodes: 500
  batch_size: null
  humans:
  - 5
  - 10
  - 15
  discomfort_dist: 0.25
  gamma: 0.99
  bootstrap: 1000
  bootstrap_seed: 0
  render_episodes: []
  gif: false
  test_preference:
  - 0.25
  - 0
  - 1.0
  allow_config_mismatch: false
  speed_cap: null
  select: none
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
output_dir: outputs
action_frame: robot
speed_cap: deploy
select:
  mode: preference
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
side_habit_episodes: 200
experiment_name: navidiff
run_dir: ${output_dir}/${experiment_name}/seed${seed}
train:
  resume: true
  init_from: null
  max_iterations: null
  checkpoint_every: 10
  eval_every: 10
  eval_episodes: 50
  final_eval: true
  test_policy: last
  progress: true
pretrain:
  _target_: navidiff.objectives.ppo.make_ppo_loss
  name: ppo
  num_envs: 64
  rollout_steps: 25
  total_frames: 200000
  epochs: 5
  minibatches: 2
  clip_epsilon: 0.2
  gamma: 0.99
  lmbda: 0.95
  critic_coeff: 0.25
  entropy_coeff: 0.0
  loss_critic_type: l2
  normalize_advantage: true
  clip_value: 0.2
  lr: 0.001
  adam_eps: 1.0e-05
  target_kl: null
  max_grad_norm: 0.5
  anneal_lr: true
  value_pass: one
  train_reward: preference
  train_reward_weights:
    w_dist: 0.0
    w_speed: 0.0
    w_side: 2.0
    side_radius: null
    w_pass: null
