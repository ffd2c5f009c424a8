# SAC fine-tuning with TorchRL's stock SACLoss (model_design.md section 8; docs/training.md), run by
# navidiff.train.off_policy.run_sac. NaviSTAR / B-Pref values where they exist; CPU-sized batch and buffer.
_target_: navidiff.train.off_policy.make_sac_loss  # builder, called as builder(cfg.algo, actor, qvalue)
name: sac  # algorithm name: recipes/train.py dispatches on it
init_from: null  # PPO checkpoint.pt whose actor initialises the policy (same model.* config); null = from scratch
num_envs: 32  # envs stepped together by the collector
frames_per_batch: 320  # frames collected between update rounds (10 steps per env)
total_frames: 200000  # env frames to train
batch_size: 256  # transitions per SAC update (NaviSTAR / B-Pref: 1024)
buffer_size: 200000  # uniform replay capacity (LazyTensorStorage)
updates_per_batch: 8  # SAC updates per collected batch (update-to-data ratio 8 / 320)
q_warmup_updates: 200  # first updates train the Q-networks only, actor frozen (the PPO critic is a V, not a Q)
gamma: 0.99  # discount per control step
tau: 0.005  # soft target update rate (NaviSTAR critic_tau)
target_update_every: 2  # updates between soft target updates (NaviSTAR critic_target_update_frequency)
actor_lr: 1.0e-4  # actor Adam learning rate (NaviSTAR)
qvalue_lr: 3.0e-4  # Q-networks Adam learning rate (NaviSTAR 1e-4; 3e-4 for the short CPU budget)
alpha_lr: 1.0e-4  # temperature Adam learning rate (NaviSTAR)
alpha_init: 0.1  # initial temperature (NaviSTAR init_temperature)
min_alpha: 1.0e-3  # temperature clamp, low (mixtures can run alpha away; pH-MARL clamps too)
max_alpha: 1.0  # temperature clamp, high
target_entropy: -2.0  # -|A| for the 2-D command
q_hidden: [256, 256]  # MLP widths of each Q-network on [robot_feat, action] (own encoder per network)
q_reads_preference: false  # true: each Q-network reads [robot_feat, action, preference] (the learned reward depends on I_C); true in experiment=navidiff (measured on Table P: docs/models.md)
val_episodes: null  # validation episodes of this stage every train.eval_every iterations (null: train.eval_episodes)
best_by: success  # how validation picks policy_best.pt: success (highest success rate) | return (with init_from the pre-trained policy is the first candidate and sets the floor "its success - best_success_tolerance"; a later policy wins with success >= floor and a higher mean discounted env return) | trained (the same floor, then the higher discounted return of the reward the stage trains on: the env reward here; algo=rlhf: docs/training.md § Which fine-tuned policy is tested)
best_success_tolerance: 0.01  # best_by=return / trained: success-rate drop below the first candidate a later candidate may have
test_policy: null  # the policy the final evaluation tests: null (train.test_policy) | last | best (policy_best.pt)
max_grad_norm: 10.0  # gradient-norm clip per optimizer (actor, Q, alpha)
anchor_coeff: 0.0  # weight of the actor's anchor to the pre-trained policy (navidiff.train.anchor; issue 15): actor loss += coeff * D, D = mean squared distance of the two policies' component actions (normalised units: 1 = half the box width); 0 = plain SAC; needs init_from or a pretrain stage
anchor_bound: null  # null: the fixed weight anchor_coeff; a number: keep sqrt(D) <= this by dual ascent on the weight (starting at anchor_coeff), like SAC's temperature
anchor_lr: 0.05  # anchor_bound: Adam learning rate of log(weight) (a step moves the weight by up to ~5 %)
anchor_kp: 1.0  # anchor_bound: proportional gain; the weight applied is exp(log(weight) + kp * max(0, D / bound^2 - 1)), so a violation is answered in the same minibatch (PI Lagrangian, navidiff.train.anchor); 0 = plain dual ascent
