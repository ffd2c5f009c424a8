# @package _global_
# NaviDIFF (PPO stage): spatial-temporal encoder -> port-Hamiltonian layer -> leapfrog diffusion actor anchored at
# the PH action, conditioned on I_C. Same env, reward and PPO as experiment=navistar.
#   python recipes/train.py experiment=navidiff
defaults:  # experiment=navistar plus both stage swaps
  - navistar  # conf/experiment/navistar.yaml
  - override /model/ph: port_hamiltonian  # PH stage
  - override /model/actor: diffusion  # diffusion actor
  - _self_  # fields below override
experiment_name: navidiff  # run folder outputs/navidiff/seed<seed>, policy name in reports
