# @package _global_
# Table I row: the non-learned orca robot policy (conf/policy/orca.yaml), evaluated in the NaviSTAR setting like the
# learned ones (train.py runs no training for algo=none: it writes metrics.json into run_dir).
#   python recipes/train.py experiment=orca
defaults:  # the NaviSTAR setting, no training
  - navistar  # conf/experiment/navistar.yaml: env, reward, evaluation protocol
  - override /policy: orca  # the robot policy
  - override /algo: none  # evaluate only
  - _self_  # fields below override
experiment_name: orca  # run folder outputs/orca/seed<seed>, policy name in reports
