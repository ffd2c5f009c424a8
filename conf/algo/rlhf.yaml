# RLHF fine-tuning (model_design.md sections 7-8; docs/training.md): SAC (every field of conf/algo/sac.yaml) on a
# learned reward; feedback rounds on a PEBBLE schedule label segment pairs (scripted teacher or people through
# recipes/label.py), retrain the reward ensemble and relabel the whole replay buffer. Run by navidiff.train.rlhf.
defaults:  # SAC's fields first
  - sac  # conf/algo/sac.yaml
  - _self_  # the fields below override / extend it
name: rlhf  # algorithm name: recipes/train.py dispatches on it
q_warmup_updates: 400  # Q-only updates first (SAC default 200): with 200 and actor_lr 1e-4 the PPO policy collapsed (docs/training.md)
val_episodes: 500  # validation episodes (95 % interval of a success rate near 0.9: +-2.6 points, so candidates 5 points apart are told apart)
best_by: return  # the pre-trained policy is the first candidate; a fine-tuned one replaces it only with success >= its success - 1 point and a higher discounted env return (the env's own reward: the preference terms are not in it, so this rule cannot see what the labels teach; docs/training.md § Which fine-tuned policy is tested)
test_policy: best  # test policy_best.pt: the fine-tuning stage cannot end below what validation says pre-training reached
actor_lr: 1.0e-5  # conservative actor step on a fresh Q and a learned reward (SAC default 1e-4)
anchor_coeff: 10.0  # the actor anchored to the pre-trained policy (SAC default 0 = none; docs/training.md § Anchoring): without it the fine-tuned policy fell from 97 % to 45 % validation success (seed 0, 32k frames), with it stayed at 98 %; starting weight of the bound's dual variable
anchor_bound: 0.2  # RMS distance (normalised action units; m/s for the 1 m/s box) of the component actions to the pre-trained policy's, kept by dual ascent on the weight
segment_length: 20  # H, steps per segment (5 s); terminated episodes are padded with flagged absorbing steps
segment_tail_pad: 0  # up to this many absorbing steps after an ended episode (0 .. H-1; H-1: any start, so segments show the episode end more often; issue 15); 0 = B-Pref's uniform starts within the episode
seed_frames: 3200  # frames collected before the first feedback round (the actor's own PPO behaviour)
num_interact: 6400  # frames between feedback rounds (PEBBLE num_interact)
queries_per_round: 100  # labelled pairs per round (PEBBLE reward_batch)
max_feedback: 300  # total labels; rounds stop after this many (PEBBLE max_feedback)
query_selection: disagreement  # uniform | disagreement (top ensemble std of P(right better) among candidates)
candidate_factor: 10  # disagreement: candidates = candidate_factor x queries_per_round (PEBBLE large_batch)
learned_reward: all  # all: the reward model replaces the env reward on every step (the paper's r_psi) | social: success / collision steps keep the env's outcome reward (env.reward), the model learns the rest (issue 15: its tanh range cannot carry +10 / -20) | residual: reward = env reward + model (the model learns only what the teacher adds; it starts at 0) | env / oracle: no feedback, the same SAC stage on the env reward / on the teachers' true reward (the controls of docs/training.md § Learned reward)
teacher: oracle  # oracle | mistake | noisy | skip | myopic | equal (B-Pref) | human (labels from the label store)
label_store: ${run_dir}/labels.sqlite  # SQLite (WAL) file of segments, queries and labels
human_wait_s: 0.0  # teacher=human: seconds to wait for answers each round (0: use whatever is labelled)
episode_fifo: 200  # finished episodes kept for segment sampling (PEBBLE keeps 100)
reward_members: 3  # reward ensemble size (B-Pref de)
reward_k_nearest: 5  # nearest humans in the reward model's fixed-size features
reward_epochs: 50  # max epochs per round (B-Pref reward_update 200); early stop on held-out accuracy
reward_batch: 128  # pairs per reward-model step (B-Pref train_batch_size)
reward_lr: 3.0e-4  # reward-model Adam learning rate (B-Pref)
reward_inputs: raw  # raw: robot, k nearest humans, static obstacle, preference, action, absorbing flag | compliance: also the step's gap short of the preferred distance, speed deviation and wrong-side passes (navidiff.rlhf.reward_model)
reward_net: mlp  # mlp: B-Pref's gen_net (3 x 256, tanh output) | linear: 3 weights on the compliance inputs only (needs reward_inputs=compliance; docs/training.md § Learned reward)
reward_target_acc: 0.97  # a fit stops once held-out accuracy exceeds this (B-Pref 0.97; 1.0 = never)
reward_patience: 10  # ... or after this many epochs without a better held-out accuracy
