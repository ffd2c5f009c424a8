# @package _global_
# Table I row: the non-learned social_force robot policy (conf/policy/social_force.yaml), evaluated in the NaviSTAR setting like the
# learned ones (train.py runs no training for algo=none: it writes metrics.json into run_dir).
#   python recipes/train.py experiment=social_force
defaults:  # the NaviSTAR setting, no training
  - navistar  # conf/experiment/navistar.yaml: env, reward, evaluation protocol
  - override /policy: social_force  # the robot policy
  - override /algo: none  # evaluate only
  - _self_  # fields below override
experiment_name: social_force  # run folder outputs/social_force/seed<seed>, policy name in reports
