# @package _global_
# RGL (Chen et al. 2020) trained as RelationalGraphLearning's value-based policy (configs/icra_benchmark/rgl.py, name
# 'gcn'): CrowdNav's value learning (imitation of ORCA, then deep V-learning with a one-step lookahead over 81 actions;
# conf/algo/value.yaml, docs/baselines.md § Value learning) with that repository's training values (Adam, imitation
# lr and episodes, target update); the humans are propagated at constant velocity (its query_env = False branch), not
# by RGL's learned state predictor. Env as experiment=rgl with CrowdNav's reward.
#   python recipes/train.py experiment=rgl_value
defaults:  # groups of this experiment (applied after conf/config.yaml's defaults)
  - override /env: navistar  # NaviSTAR's circle crossing, R = 9 m, as experiment=rgl
  - override /reward: crowdnav  # CrowdNav's reward: +1 success, -0.25 collision, discomfort 0.2 m x 0.5
  - override /model/encoder: rgl  # RGL's graph convolutions over a learned relation matrix
  - override /algo: value  # CrowdNav's imitation + deep V-learning
experiment_name: rgl_value  # run folder outputs/rgl_value/seed<seed>, policy name in reports
history: 0  # the value network reads the newest frame only (no window)
env:  # the evaluated setting, as experiment=rgl
  num_humans: 10  # Table I's middle column; evaluation also runs 5 and 15
  human_policy: orca  # ORCA humans
  robot:  # the robot
    visible: false  # humans do not react to the robot
model:  # RGL's graph (RelationalGraphLearning crowd_nav/configs/icra_benchmark/rgl.py: gcn X_dim 32, wr/wh 64-32, 2 layers, embedded Gaussian, one graph for all layers, skip connections)
  encoder:  # RGL's widths (conf/model/encoder/rgl.yaml defaults)
    d_model: 32  # X_dim
    hidden: 64  # wr_dims / wh_dims 64, 32
    layers: 2  # num_layer
    skip: true  # configs/icra_benchmark/rgl.py gcn.skip_connection = True: H' = ReLU(A H W) + H (the encoder's default too)
algo:  # RelationalGraphLearning's training values (configs/icra_benchmark/config.py) where they differ from CrowdNav's (conf/algo/value.yaml)
  value_hidden: [150, 100, 100]  # RGL's planning_dims 150, 100, 100, 1: the value MLP on the robot node's feature
  optimizer: adam  # trainer.optimizer = 'Adam' (CrowdNav: SGD with momentum 0.9)
  il_episodes: 2000  # imitation_learning.il_episodes (CrowdNav: 3000)
  il_learning_rate: 0.001  # imitation_learning.il_learning_rate (CrowdNav: 0.01)
  target_update_interval: 1000  # train.target_update_interval (CrowdNav: 50)
train:  # loop cadence
  checkpoint_every: 8  # iterations (200 episodes at 25 envs) between checkpoints
  eval_every: 40  # iterations between validations: 1000 episodes, CrowdNav's evaluation_interval
