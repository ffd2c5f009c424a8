# @package _global_
# Baseline DS-RNN (Liu et al. 2021): edge and node GRUs with attention over the window (conf/model/encoder/dsrnn.yaml).
# Trained like experiment=navistar: same env, reward, Gaussian head, critic, PPO values and CPU budget.
# DS-RNN was trained with PPO in its paper too; here with navidiff's PPO, Gaussian head and budget, as every
# policy of the comparison.
#   python recipes/train.py experiment=dsrnn
defaults:  # experiment=navistar with this baseline's encoder
  - navistar  # conf/experiment/navistar.yaml: env, reward, Gaussian head, critic, PPO values and budget
  - override /model/encoder: dsrnn  # the baseline's encoder, its default (CPU-sized) widths
  - _self_  # fields below override
experiment_name: dsrnn  # run folder outputs/dsrnn/seed<seed>, policy name in reports
