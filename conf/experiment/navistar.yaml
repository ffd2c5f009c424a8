# @package _global_
# NaviSTAR baseline: spatial-temporal transformer encoder + TanhNormal Gaussian head + PPO, 10 ORCA humans, robot
# invisible (env=navistar, reward=navistar). CPU-sized: a small encoder, the critic on the actor's encoder, 64 envs x 25 steps,
# lr 1e-3 annealed over 400k frames (docs/training.md); NaviSTAR's own sizes and PPO values are one override away (model.encoder.d_model=128 ...
# algo.num_envs=50 algo.rollout_steps=50 algo.lr=4e-5 algo.total_frames=20000000).
#   python recipes/train.py experiment=navistar
defaults:  # groups of this experiment (applied after conf/config.yaml's defaults)
  - override /env: navistar  # NaviSTAR's circle crossing, R = 9 m
  - override /reward: navistar  # +10 success, -20 collision, discomfort and progress terms
  - override /model/encoder: star  # spatial-temporal transformer
  - override /model/actor: gaussian  # TanhNormal head in the action box
  - override /model/critic: value  # V(s) on the actor's encoder (share_encoder below)
  - override /algo: ppo  # NaviSTAR's PPO values (conf/algo/ppo.yaml), budget below
experiment_name: navistar  # run folder outputs/navistar/seed<seed>, policy name in reports
env:  # the evaluated setting, spelled out
  num_humans: 10  # Table I's middle column; evaluation also runs 5 and 15
  human_policy: orca  # ORCA humans
  robot:  # the robot
    visible: false  # humans do not react to the robot
model:  # the star encoder at its CPU-sized defaults (conf/model/encoder/star.yaml; NaviSTAR: d 128, 8 heads, FFN 1024)
  critic:  # value head
    hidden: [64, 64]  # value MLP
    share_encoder: true  # the value MLP reads the actor's robot_feat (NaviSTAR's PPO shares its base): 1.6x the frames/s of a second encoder (docs/training.md § Speed)
algo:  # batch and budget (the PPO loss values stay NaviSTAR's: clip 0.2, 5 epochs, 2 minibatches, GAE 0.99 / 0.95)
  num_envs: 64  # NaviSTAR: 50 processes; 64 x 25 = 1600 frames per iteration (NaviSTAR: 2500); 64 envs step at ~1.5-2x the frames/s of 32 (docs/training.md § Speed)
  rollout_steps: 25  # NaviSTAR num_steps 50; the same 1600 frames and 800-frame minibatches as 32 x 50, GAE bootstrapped after 25 steps
  total_frames: 400000  # 250 iterations, ~9 min on one thread (NaviSTAR: 20e6 steps); 5 of 5 seeds >= 95 % at 10 humans, docs/training.md § Learning curves
  lr: 1.0e-3  # NaviSTAR's 4e-5 needs millions of frames; 1e-3 learns in ~100 iterations here
  anneal_lr: true  # linear decay to 0 over total_frames: kept constant, 1e-3 peaks at 80-160k frames and then degrades (docs/training.md § Learning curves)
train:  # loop cadence
  checkpoint_every: 10  # iterations between checkpoints
  eval_every: 10  # iterations between validations (16k frames: the learning curve's resolution)
  eval_episodes: 50  # validation episodes
