# @package _global_
# Demo (make demo): the NaviSTAR-style model (small spatial-temporal encoder + Gaussian head + PPO) trained for
# a few minutes on CPU at 10 ORCA humans, then evaluated on 100 test episodes per setting (5 / 10 / 15 humans).
#   python recipes/train.py experiment=demo
defaults:  # groups of this experiment
  - override /env: navistar  # NaviSTAR's circle crossing
  - override /reward: navistar  # NaviSTAR's reward
  - override /model/encoder: star  # spatial-temporal transformer, shrunk below
  - override /model/actor: gaussian  # TanhNormal head
  - override /model/critic: value  # V(s)
  - override /algo: ppo  # NaviSTAR's PPO values except those below
experiment_name: demo  # run folder outputs/demo/seed<seed>
model:  # small sizes so that a few CPU minutes make visible progress
  encoder:  # star encoder
    d_model: 32  # token width
    heads: 2  # attention heads
    ffn: 64  # feed-forward width
    spatial_layers: 1  # spatial block depth
    temporal_layers: 1  # temporal block depth
    fusion_layers: 1  # fusion block depth
  actor:  # Gaussian head
    hidden: [64, 64]  # head MLP
  critic:  # value head
    hidden: [64, 64]  # value MLP
algo:  # a short run
  num_envs: 32  # envs per batch
  rollout_steps: 50  # 1600 frames per iteration
  total_frames: 80000  # 50 iterations, ~3.5 min at ~400 frames/s on one CPU thread
  lr: 1.0e-3  # 25x NaviSTAR's 4e-5: progress within minutes (measured: 3e-4 reached ~0.1 success at 64k frames, 1e-3 ~0.4)
train:  # loop cadence
  checkpoint_every: 10  # iterations between checkpoints
  eval_every: 20  # iterations between validations
  eval_episodes: 32  # validation episodes
eval:  # a lighter final evaluation than the 500-episode protocol
  episodes: 100  # test episodes per setting, from the test seed stream (the 500-episode protocol: eval.episodes=500)
  bootstrap: 200  # bootstrap resamples
