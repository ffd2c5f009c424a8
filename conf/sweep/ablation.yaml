# @package _global_
# The NaviDIFF ablation (Table I rows NaviSTAR, NaviSTAR+PH, NaviSTAR+Diff, NaviDIFF): the four experiments x seeds,
# one shared CPU-sized budget so that the rows differ only in their stage choices.
#   python recipes/train.py -m sweep=ablation                       # 4 experiments x 3 seeds
#   python recipes/train.py -m sweep=ablation seed=0                # one seed
#   python recipes/table.py outputs/ablation/*/seed*                # Table I rows (recipes/table.py)
defaults:  # the ablation compares the PPO stage of all four
  - override /algo: ppo  # experiment=navidiff alone runs PPO then RLHF + SAC; here every row stops after PPO
  - _self_  # fields below
pretrain: null  # no separate pre-training stage: PPO is the whole run
output_dir: outputs/ablation  # run folders outputs/ablation/<experiment>/seed<seed> (apart from full-budget runs)
model:  # the same small encoder for all four (the full-size star is ~4x slower per frame on CPU)
  encoder:  # star encoder of actor and critic
    d_model: 32  # token width
    heads: 2  # attention heads
    ffn: 64  # feed-forward width
    spatial_layers: 1  # spatial block depth
    temporal_layers: 1  # temporal block depth
    fusion_layers: 1  # fusion block depth
  critic:  # value head
    hidden: [64, 64]  # value MLP
algo:  # the shared budget
  num_envs: 64  # envs per batch (as experiment=navistar)
  rollout_steps: 25  # 64 x 25 = 1600 frames per iteration
  total_frames: 160000  # frames per run (100 iterations)
  lr: 1.0e-3  # the demo's learning rate (NaviSTAR's 4e-5 needs millions of frames)
env:  # identical conditions for the four rows: constant preferences (experiment=navidiff alone draws them)
  preference:  # the defaults of conf/env/navistar.yaml
    social_distance_range: [0.25, 0.25]  # m
    sides: [0]  # no passing side
    speed_fraction_range: [1.0, 1.0]  # full speed
train:  # loop cadence
  checkpoint_every: 10  # iterations between checkpoints
  eval_every: 10  # iterations between validations
  eval_episodes: 50  # validation episodes
hydra:  # the sweep itself
  sweeper:  # basic sweeper: the cartesian product below, one job each
    params:  # what varies
      experiment: navistar,navistar_ph,navistar_diff,navidiff  # the four stage choices
      seed: 0,1,2  # seeds
