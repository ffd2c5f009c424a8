# @package _global_
# Ablation NaviSTAR+PH: the NaviSTAR baseline with the port-Hamiltonian stage between encoder and Gaussian head
# (the head's location is anchored at the PH action). Same env, reward and PPO as experiment=navistar.
#   python recipes/train.py experiment=navistar_ph
defaults:  # experiment=navistar plus one stage swap
  - navistar  # conf/experiment/navistar.yaml
  - override /model/ph: port_hamiltonian  # the swap
  - _self_  # fields below override
experiment_name: navistar_ph  # run folder outputs/navistar_ph/seed<seed>, policy name in reports
