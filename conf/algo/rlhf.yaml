# RLHF fine-tuning (model_design.md sections 7-8; docs/training.md): SAC (every field of conf/algo/sac.yaml) on a
# learned reward; feedback rounds on a PEBBLE schedule label segment pairs (scripted teacher or people through
# recipes/label.py), retrain the reward ensemble and relabel the whole replay buffer. Run by navidiff.train.rlhf.
# algo=rlhf_ppo is the same feedback stage on PPO (conf/algo/rlhf_ppo.yaml).
defaults:  # SAC's fields first, then the feedback fields both RLHF stages share
  - sac  # conf/algo/sac.yaml
  - parts/feedback@_here_  # conf/algo/parts/feedback.yaml: segments, rounds, teacher, label store, reward model
  - _self_  # the fields below override / extend them
name: rlhf  # algorithm name: recipes/train.py dispatches on it
total_frames: 32000  # frames of RLHF + SAC fine-tuning (3 feedback rounds x 100 labels at the feedback.yaml schedule; issue 15's runs)
q_warmup_updates: 400  # Q-only updates first (SAC default 200): with 200 and actor_lr 1e-4 the PPO policy collapsed (docs/training.md)
val_episodes: 500  # validation episodes (95 % interval of a success rate near 0.9: +-2.6 points, so candidates 5 points apart are told apart)
best_by: return  # the pre-trained policy is the first candidate; a fine-tuned one replaces it only with success >= its success - 1 point and a higher discounted env return (the env's own reward: the preference terms are not in it, so this rule cannot see what the labels teach; docs/training.md § Which fine-tuned policy is tested)
test_policy: best  # test policy_best.pt: the fine-tuning stage cannot end below what validation says pre-training reached
actor_lr: 1.0e-5  # conservative actor step on a fresh Q and a learned reward (SAC default 1e-4)
anchor_coeff: 10.0  # the actor anchored to the pre-trained policy (SAC default 0 = none; docs/training.md § Anchoring): without it the fine-tuned policy fell from 97 % to 45 % validation success (seed 0, 32k frames), with it stayed at 98 %; starting weight of the bound's dual variable
anchor_bound: 0.2  # RMS distance (normalised action units; m/s for the 1 m/s box) of the component actions to the pre-trained policy's, kept by dual ascent on the weight
