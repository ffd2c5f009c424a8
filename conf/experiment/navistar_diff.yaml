# @package _global_
# Ablation NaviSTAR+Diff: the NaviSTAR baseline with the leapfrog diffusion actor (mixture over K candidates)
# instead of the Gaussian head, no port-Hamiltonian stage (the initializer is not anchored).
#   python recipes/train.py experiment=navistar_diff
defaults:  # experiment=navistar plus one stage swap
  - navistar  # conf/experiment/navistar.yaml
  - override /model/actor: diffusion  # the swap
  - _self_  # fields below override
experiment_name: navistar_diff  # run folder outputs/navistar_diff/seed<seed>, policy name in reports
