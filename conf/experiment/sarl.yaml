# @package _global_
# Baseline SARL (Chen et al. 2019, CrowdNav): attention over robot-human pairs (conf/model/encoder/sarl.yaml).
# Trained like experiment=navistar: same env, reward, Gaussian head, critic, PPO values and CPU budget.
# SARL learned a value network by value learning with a one-step lookahead; here PPO trains the same kind
# of encoder with a TanhNormal Gaussian head, so that every policy of the comparison learns under identical conditions.
#   python recipes/train.py experiment=sarl
defaults:  # experiment=navistar with this baseline's encoder
  - navistar  # conf/experiment/navistar.yaml: env, reward, Gaussian head, critic, PPO values and budget
  - override /model/encoder: sarl  # the baseline's encoder, its default (CPU-sized) widths
  - _self_  # fields below override
experiment_name: sarl  # run folder outputs/sarl/seed<seed>, policy name in reports
