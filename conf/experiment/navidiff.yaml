# @package _global_
# NaviDIFF, the full pipeline: spatial-temporal encoder -> port-Hamiltonian layer -> leapfrog diffusion actor anchored
# at the PH action and conditioned on I_C; PPO pre-training (node `pretrain`, NaviSTAR's PPO values), then RLHF: PPO
# on a reward model learned from preferences (algo=rlhf_ppo, reward=preference; the paper fine-tunes with SAC, which is
# algo=rlhf: on this CPU budget SAC did not improve the preference terms even on the true reward, PPO did; docs/training.md
# § Fine-tuning on PPO). Since 2026-12-22 the actor is side-mirrored and the PPO stage trains on the env reward plus the
# passing-side term (the paper's pipeline: pretrain.train_reward=env pretrain.train_reward_weights=null model.actor.side_mirror=false).
# sweep=ablation keeps only the PPO stage.
#   python recipes/train.py experiment=navidiff      # outputs/navidiff/seed0/{pretrain/, labels.sqlite, policy.pt}
defaults:  # experiment=navistar plus both stage swaps and the RLHF stage
  - navistar  # conf/experiment/navistar.yaml
  - /algo@pretrain: ppo  # the PPO pre-training stage (conf/algo/ppo.yaml at node `pretrain`)
  - override /model/ph: port_hamiltonian  # PH stage
  - override /model/actor: diffusion  # diffusion actor
  - override /algo: rlhf_ppo  # PPO on the learned reward after pre-training (algo=rlhf: the paper's SAC)
  - override /reward: preference  # teachers' true social reward = NaviSTAR's + preference terms
  - _self_  # fields below override
select:  # the deployed command (conf/config.yaml's select node)
  mode: preference  # the proposal (medoid candidate, the other candidates, the medoid turned) of least predicted side / gap / contact cost: the requested side and distance by construction at deploy (docs/models.md § Preference selection); the paper's deterministic action: none
side_habit_episodes: 200  # after the PPO stage: its passing habit read on 200 validation episodes; a habit on the wrong side swaps the mirror's canonical side for the RLHF stage (navidiff.train.habit; docs/models.md § Side mirror)
experiment_name: navidiff  # run folder outputs/navidiff/seed<seed>, policy name in reports
speed_cap: deploy  # the deployed command never exceeds the preference's speed_fraction * v_pref (docs/training.md § The speed cap): without it the robot drove 0.94-0.97 of v_pref whatever it was asked; with the cap in training too (train) the PPO stage's test success at 10 humans fell from 98.6-99.8 % to 78-88 % (3 seeds)
pretrain:  # PPO pre-training budget (as experiment=navistar)
  num_envs: 64  # envs per batch (as experiment=navistar)
  rollout_steps: 25  # steps per env per iteration: 1600 frames
  total_frames: 200000  # frames of pre-training; over 1M frames this stage's curves flatten at ~700k (docs/training.md § Learning curves), the budget proposed for Table I
  lr: 1.0e-3  # as experiment=navistar
  anneal_lr: true  # as experiment=navistar: linear decay to 0 over the stage's frames
  train_reward: preference  # the env reward plus the teachers' passing-side term (weights below), so that the stage forms the requested passing habit (with the mirror: one habit for both sides); the paper's PPO stage is pretrain.train_reward=env (docs/training.md § The pre-training reward)
  train_reward_weights:  # this stage only; the RLHF teachers keep preference_reward's weights
    w_dist: 0.0  # no distance term here: the RLHF stage's learned reward adds it (with it, dist_side5, success fell to 89.8-99.2 % and the side habit formed on 1 seed of 3)
    w_speed: 0.0  # no speed term: speed_cap deploy caps the command
    w_side: 2.0  # per close human ahead on the wrong side (times dt): 3 seeds (2026-12-22, nd_side2_cc), requested side 80-95 % on seeds 0 and 2, 40-43 % on seed 1, whose habit the side-habit step then swaps (docs/metrics.md § Side mirror with a side reward)
model:  # I_C into every network that judges it (measured on Table P, seed 0: docs/models.md)
  actor:  # conf/model/actor/diffusion.yaml
    init_reads_cond: true  # the LED initializer reads I_C too
    side_mirror: true  # side -1 requests run in the reflected frame where they read as +1: one passing habit serves both sides (docs/models.md § Side mirror); the paper's actor: false
  critic:  # conf/model/critic/value.yaml
    reads_preference: true  # V(s) reads the preference (the reward's preference terms depend on it)
algo:  # the RLHF stage (conf/algo/rlhf_ppo.yaml; the PPO values above apply to `pretrain` only). Set here because experiment=navistar's algo values (400k frames, ...) would win over the algo group's; issue 15's SAC stage is algo=rlhf algo.num_envs=32 algo.total_frames=32000
  num_envs: 64  # envs per batch (64 x 25 = 1600 frames per iteration, as the PPO stage)
  rollout_steps: 25  # steps per env per iteration (PPO)
  total_frames: 128000  # frames of fine-tuning: 80 PPO iterations, 3 feedback rounds x 100 labels at the parts/feedback.yaml schedule (3200, 9600, 16000 frames), 112k frames on the last model; with conf/algo/rlhf_ppo.yaml's target_kl null (docs/training.md § Fine-tuning on PPO)
  lr: 3.0e-4  # PPO Adam learning rate, decayed linearly to 0 over the stage (anneal_lr): 1e-3 (the PPO stage's start) made the first fine-tuning iteration clip 78-87 % of the ratios and dropped seed 1's validation success by 6 points (13 in a 128k-frame run); 3e-4 kept it, and its test success summed over 3 seeds x 3 crowd sizes is above the PPO stage's (docs/training.md § Fine-tuning on PPO)
  anneal_lr: true  # linear decay to 0 over the stage's frames
  q_reads_preference: true  # with algo=rlhf (SAC): each Q-network reads the preference (PPO's critic reads it through model.critic above)
  # the learned reward (docs/training.md § Learned reward; the paper's reading, B-Pref's MLP replacing the env reward:
  # algo.learned_reward=all algo.reward_inputs=raw algo.reward_net=mlp algo.reward_lr=3e-4 algo.reward_epochs=50
  # algo.reward_target_acc=0.97 algo.reward_patience=10 algo.reward_select=accuracy algo.best_by=return): on the seed-0 PPO policy's data, 300 oracle labels gave it
  # 0.78 agreement with the teacher on fresh pairs, below the env reward alone (0.89); this one 0.975
  learned_reward: residual  # reward = env reward + the model: the model learns only what the teacher adds
  reward_inputs: compliance  # the step's gap shortfall, speed deviation and wrong-side passes in the features
  reward_net: linear  # 3 weights on those: how much the teacher minds each, on the env reward's scale
  reward_lr: 1.0e-2  # 3 weights from 0: a larger step than the MLP's 3e-4
  reward_epochs: 200  # at most (B-Pref's reward_update)
  reward_target_acc: 1.0  # no stop on accuracy (with the env reward in the logit, held-out accuracy starts near 1)
  reward_patience: 30  # epochs without a better held-out score
  reward_select: loss  # keep the epoch of the best held-out Bradley-Terry loss: with held-out accuracy (B-Pref's) the fit stopped where accuracy first saturated, the distance weight at 1/10 of the teacher's (seed 1: -0.24 vs -2.5 per m and step), and PPO on that reward went closer to people (docs/training.md § Learned reward)
env:  # per-episode preferences so that I_C varies and the teachers' preference terms matter
  preference:  # drawn per episode (conf/env/navistar.yaml documents the fields)
    social_distance_range: [0.2, 0.6]  # m
    sides: [-1, 0, 1]  # left, none, right
    speed_fraction_range: [0.6, 1.0]  # fraction of v_pref
