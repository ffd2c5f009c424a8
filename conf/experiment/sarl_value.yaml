# @package _global_
# SARL (Chen et al. 2019, CrowdNav) trained as in CrowdNav: a value network V(s) by imitation of ORCA, then deep
# V-learning with a one-step lookahead over 81 actions (conf/algo/value.yaml, docs/baselines.md § Value learning). Env as
# experiment=sarl (NaviSTAR's setting, 10 ORCA humans, robot invisible) with CrowdNav's reward.
#   python recipes/train.py experiment=sarl_value
defaults:  # groups of this experiment (applied after conf/config.yaml's defaults)
  - override /env: navistar  # NaviSTAR's circle crossing, R = 9 m, as experiment=sarl
  - override /reward: crowdnav  # CrowdNav's reward: +1 success, -0.25 collision, discomfort 0.2 m x 0.5
  - override /model/encoder: sarl  # SARL's attentive pooling of robot-human pairs
  - override /algo: value  # CrowdNav's imitation + deep V-learning
experiment_name: sarl_value  # run folder outputs/sarl_value/seed<seed>, policy name in reports
history: 0  # the value network reads the newest frame only (no window)
env:  # the evaluated setting, as experiment=sarl
  num_humans: 10  # Table I's middle column; evaluation also runs 5 and 15
  human_policy: orca  # ORCA humans
  robot:  # the robot
    visible: false  # humans do not react to the robot
model:  # CrowdNav's SARL value network (policy.config [sarl])
  encoder:  # CrowdNav's widths
    d_model: 50  # mlp2's output h_i (mlp2_dims 100, 50)
    mlp1: [150, 100]  # mlp1_dims 150, 100
    mlp2: [100]  # mlp2_dims 100, 50 (the 50 is d_model)
    attention: [100, 100]  # attention_dims 100, 100, 1
    mlp3: [150, 100, 100]  # mlp3_dims 150, 100, 100, 1: its linear output (d_model) and the linear value head compose into the last layer 100 -> 1
algo:  # CrowdNav's values (conf/algo/value.yaml)
  value_hidden: []  # linear head on robot_feat: mlp3 is 150-100-100-1 as CrowdNav's
train:  # loop cadence
  checkpoint_every: 8  # iterations (200 episodes at 25 envs) between checkpoints
  eval_every: 40  # iterations between validations: 1000 episodes, CrowdNav's evaluation_interval
