# @package _global_
# Baseline CADRL (Chen et al. 2017): a pairwise network on the nearest human (conf/model/encoder/cadrl.yaml).
# Trained like experiment=navistar: same env, reward, Gaussian head, critic, PPO values and CPU budget.
# CADRL learned a value network by value learning with a one-step lookahead; here PPO trains the same kind
# of encoder with a TanhNormal Gaussian head, so that every policy of the comparison learns under identical conditions.
#   python recipes/train.py experiment=cadrl
defaults:  # experiment=navistar with this baseline's encoder
  - navistar  # conf/experiment/navistar.yaml: env, reward, Gaussian head, critic, PPO values and budget
  - override /model/encoder: cadrl  # the baseline's encoder, its default (CPU-sized) widths
  - _self_  # fields below override
experiment_name: cadrl  # run folder outputs/cadrl/seed<seed>, policy name in reports
