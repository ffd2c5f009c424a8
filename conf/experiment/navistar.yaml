# @package _global_
# NaviSTAR baseline: spatial-temporal transformer encoder + TanhNormal Gaussian head + PPO with NaviSTAR's
# values, 10 ORCA humans, robot invisible (env=navistar, reward=navistar). Changes from NaviSTAR: docs/training.md.
#   python recipes/train.py experiment=navistar
defaults:  # groups of this experiment (applied after conf/config.yaml's defaults)
  - override /env: navistar  # NaviSTAR's circle crossing, R = 9 m
  - override /reward: navistar  # +10 success, -20 collision, discomfort and progress terms
  - override /model/encoder: star  # spatial-temporal transformer
  - override /model/actor: gaussian  # TanhNormal head in the action box
  - override /model/critic: value  # V(s) with its own encoder
  - override /algo: ppo  # NaviSTAR's PPO values (conf/algo/ppo.yaml)
experiment_name: navistar  # run folder outputs/navistar/seed<seed>, policy name in reports
env:  # the evaluated setting, spelled out
  num_humans: 10  # Table I's middle column; evaluation also runs 5 and 15
  human_policy: orca  # ORCA humans
  robot:  # the robot
    visible: false  # humans do not react to the robot
algo:  # batch sizes for the batched env (PPO values stay NaviSTAR's)
  num_envs: 64  # NaviSTAR: 50 processes; 64 x 50 = 3200 frames per iteration (NaviSTAR: 2500)
  rollout_steps: 50  # NaviSTAR num_steps
  total_frames: 2000000  # 625 iterations (NaviSTAR: 20e6 steps)
train:  # loop cadence
  checkpoint_every: 10  # iterations between checkpoints
  eval_every: 25  # iterations between validations (50 episodes each)
