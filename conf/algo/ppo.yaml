# PPO with NaviSTAR's values (SAN-NaviSTAR onpolicy/ppo.py + crowd_nav/configs/config.py; design.md section 6).
# Built by make_ppo_loss(cfg.algo, actor, critic) -> (ClipPPOLoss, GAE); run by navidiff.train.on_policy.run_ppo.
# TorchRL's own defaults differ (entropy_coeff 0.01, smooth_l1 critic): every value is set here.
_target_: navidiff.objectives.ppo.make_ppo_loss  # builder, called as builder(cfg.algo, actor, critic)
name: ppo  # algorithm name checked by the builder
num_envs: 64  # B, envs stepped together in one batched CrowdNavEnv (NaviSTAR: 50 processes)
rollout_steps: 50  # steps per env per iteration (NaviSTAR num_steps); frames_per_batch = num_envs * rollout_steps
total_frames: 2000000  # env frames (steps summed over envs) to train; rounded up to whole iterations (NaviSTAR: 20e6)
epochs: 5  # passes over each batch (NaviSTAR ppo_epoch)
minibatches: 2  # minibatches per epoch, size frames_per_batch / minibatches (NaviSTAR num_mini_batch)
clip_epsilon: 0.2  # ratio clip 1 +- eps (NaviSTAR clip_param)
gamma: 0.99  # discount per control step (NaviSTAR gamma)
lmbda: 0.95  # GAE lambda (NaviSTAR gae_lambda)
critic_coeff: 0.25  # NaviSTAR value_loss_coef 0.5 x its 0.5 * MSE; torchrl's l2 is the plain MSE, so 0.25 here
entropy_coeff: 0.0  # NaviSTAR's entropy_coef 0 (torchrl's default is 0.01); 0 switches the entropy bonus off
loss_critic_type: l2  # squared error as NaviSTAR (torchrl default smooth_l1): l2 | l1 | smooth_l1
normalize_advantage: true  # (A - mean) / (std + 1e-5) over the whole batch after GAE, as NaviSTAR
clip_value: 0.2  # clipped value loss max((V-R)^2, (V_clip-R)^2), V_clip within V_old +- 0.2 (NaviSTAR); null = unclipped
lr: 4.0e-5  # Adam learning rate (NaviSTAR and the paper: 4e-5)
adam_eps: 1.0e-5  # Adam epsilon (NaviSTAR)
target_kl: null  # null: every epoch x minibatch update; a number: an iteration's updates stop at the first minibatch whose approximate KL to the collecting policy exceeds 1.5 x target_kl (Stable-Baselines3's early stop; navidiff.train.on_policy.update); algo=rlhf_ppo: null too (0.05 from 2026-12-22 to 12-24)
max_grad_norm: 0.5  # gradient-norm clip over actor + critic parameters together (NaviSTAR max_grad_norm)
anneal_lr: false  # true: lr decays linearly to 0 over total_frames (NaviSTAR keeps it constant)
value_pass: one  # one: V(s') reused from the next step's V(s) where the episode goes on (one critic pass, the same values to float rounding); two: torchrl's separate pass over the next states
train_reward: env  # env: the env reward (env.reward, NaviSTAR's; the paper's PPO stage); preference: the teachers' true social reward, env reward - dt (w_dist shortfall + w_speed speed deviation + w_side wrong-side humans) with the preference_reward weights (navidiff.train.true_reward; docs/training.md § The pre-training reward)
train_reward_weights:  # with train_reward=preference: weights replacing preference_reward's for this stage only (null: preference_reward's); e.g. pretrain.train_reward_weights.w_dist=0 ...w_speed=0 ...w_side=4 rewards the passing side alone while the RLHF teachers keep their weights
  w_dist: null  # per metre of gap shortfall (times dt)
  w_speed: null  # per m/s off the preferred speed (times dt)
  w_side: null  # per close human ahead on the wrong side (times dt)
  side_radius: null  # m, centre distance within which a human ahead counts
  w_pass: null  # per human passed on the wrong side (a pass as the side_compliance metric counts it; this stage only, the teachers have no such term; null = 0)
