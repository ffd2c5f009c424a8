# @package _global_
# Preference reward (model_design.md section 7): the env keeps computing NaviSTAR's reward (logged, and the base of
# the scripted teachers' true social reward), the policy is trained on the learned reward model (algo=rlhf / rlhf_ppo).
defaults:  # the env's own reward
  - navistar  # conf/reward/navistar.yaml, placed at env.reward
  - _self_  # fields below
preference_reward:  # the teachers' true social reward = env reward + these preference terms (navidiff-pref-v1)
  w_dist: 10.0  # penalty per metre (times dt) below the preferred social distance
  w_speed: 1.0  # penalty per m/s (times dt) away from speed_fraction x v_pref
  w_side: 1.0  # penalty per step (times dt) with a close human ahead on the wrong side
  side_radius: 1.5  # m, humans closer than this (and ahead) count for the passing side
