# RLHF fine-tuning on PPO (docs/training.md § Fine-tuning on PPO): the feedback stage of algo=rlhf (its rounds,
# teachers, label store and reward model: conf/algo/parts/feedback.yaml) with PPO (every field of conf/algo/ppo.yaml)
# instead of SAC. Each collected batch is relabelled by the current reward model before its advantages are
# computed (an on-policy stage has no replay buffer to relabel); actor and critic start from algo.init_from (the
# pipeline's PPO stage). Run by navidiff.train.rlhf.run_rlhf -> navidiff.train.on_policy.run_ppo.
defaults:  # PPO's fields first, then the feedback fields
  - ppo  # conf/algo/ppo.yaml
  - parts/feedback@_here_  # conf/algo/parts/feedback.yaml
  - _self_  # the fields below override / extend them
name: rlhf_ppo  # algorithm name: recipes/train.py dispatches on it
init_from: null  # checkpoint the actor and critic start from (the pipeline sets it to its PPO stage's checkpoint)
target_kl: null  # no early stop (conf/algo/ppo.yaml), since 2026-12-24: from the three nd_select PPO stages over 128k frames, success at 10 humans stayed 100 % on every seed and the deployed preference cost fell on all three (intervals apart on 2); with 0.05 (from 2026-12-22) over 64k frames it fell on none, and without it over 64k on 1 (docs/training.md § Fine-tuning on PPO). The fresh Adam's first iteration then moves the policy by KL 0.1-0.3; the best-policy rule below keeps the pre-trained policy unless a fine-tuned one holds its success
init_optimizer: false  # true: Adam's moments and step counts from init_from's checkpoint too (lr and eps this stage's); false: a fresh Adam, whose first steps move every weight by about lr
num_envs: 64  # as the PPO stage of experiment=navidiff
rollout_steps: 25  # 1600 frames per iteration, as the PPO stage
total_frames: 128000  # frames of fine-tuning (80 iterations): 3 feedback rounds at the feedback.yaml schedule, then 112k frames on the last model (64k without the KL stop: the preference cost fell on 1 seed of 3)
lr: 3.0e-4  # Adam learning rate, decayed linearly to 0 over the stage (anneal_lr); as experiment=navidiff (1e-3, where its PPO stage starts, shook the warm-started policy: docs/training.md § Fine-tuning on PPO)
anneal_lr: true  # linear decay to 0 over total_frames
critic_warmup_frames: 0  # frames of critic-only updates first (the actor, and an encoder it shares with the critic, wait); 16000 = until the last of the 3 feedback rounds was tried on seed 1 and not kept: on the true reward it ended at preference cost 0.267 against 0.224 without (docs/training.md § Fine-tuning on PPO)
val_episodes: 500  # validation episodes (as algo=rlhf)
best_by: trained  # the pre-trained policy is the first candidate; a fine-tuned one replaces it with success >= its success - best_success_tolerance and a higher discounted return of the reward this stage trains on (docs/training.md § Which fine-tuned policy is tested)
best_success_tolerance: 0.01  # success-rate drop below the pre-trained policy a later candidate may have
test_policy: best  # test policy_best.pt: the fine-tuning stage cannot end below what validation says pre-training reached
