# @package _global_
# Baseline RGL (Chen et al. 2020): graph convolutions over a learned relation matrix (conf/model/encoder/rgl.yaml).
# Trained like experiment=navistar: same env, reward, Gaussian head, critic, PPO values and CPU budget.
# RGL learned a value network by value learning with a one-step lookahead (and a state predictor, not used here);
# here PPO trains the same kind of encoder with a TanhNormal Gaussian head, as every policy of the comparison.
#   python recipes/train.py experiment=rgl
defaults:  # experiment=navistar with this baseline's encoder
  - navistar  # conf/experiment/navistar.yaml: env, reward, Gaussian head, critic, PPO values and budget
  - override /model/encoder: rgl  # the baseline's encoder, its default (CPU-sized) widths
  - _self_  # fields below override
experiment_name: rgl  # run folder outputs/rgl/seed<seed>, policy name in reports
