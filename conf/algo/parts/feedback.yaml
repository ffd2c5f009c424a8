# The feedback fields of both RLHF stages (algo=rlhf: SAC, algo=rlhf_ppo: PPO), read by navidiff.train.rlhf.
# PreferenceFeedback: segments, the PEBBLE round schedule, the teacher, the label store and the reward model. Not an
# algorithm by itself (no `name`): conf/algo/rlhf.yaml and rlhf_ppo.yaml include it in their defaults.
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
reward_patience: 10  # ... or after this many epochs without a better held-out score (reward_select)
reward_select: accuracy  # the held-out score that keeps an epoch's weights: accuracy (B-Pref; the first epoch at the best accuracy) | loss (the held-out Bradley-Terry loss: fitting goes on while the likelihood improves)
