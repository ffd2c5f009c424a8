# CrowdNav's value learning of CADRL / SARL / RGL (vita-epfl/CrowdNav crowd_nav/train.py, configs/train.config and
# policy.config): imitation of ORCA demonstrations, then deep V-learning with a one-step lookahead over 81 actions.
# Run by navidiff.train.value.run_value (docs/baselines.md § Value learning); every value below is CrowdNav's unless said.
_target_: navidiff.objectives.value.make_value_optimizer  # builder of the optimizer (algo.optimizer: CrowdNav's SGD or RGL's Adam), called as builder(cfg.algo, params, lr) by navidiff.train.value.make_optimizer
name: value  # algorithm name: navidiff.train.pipeline.run_training dispatches on it
num_envs: 25  # envs stepped together (CrowdNav: 1); the lookahead scores all num_envs x 81 candidates in one forward of V
il_episodes: 3000  # ORCA demonstration episodes (train.config [imitation_learning] il_episodes); 0 skips imitation
il_num_envs: 100  # demonstration episodes simulated together (navidiff only: any value gives the same episodes)
il_epochs: 50  # passes over the memory in imitation (train.config il_epochs)
il_learning_rate: 0.01  # learning rate of imitation (train.config il_learning_rate)
il_safety_space: 0.15  # m, margin of the demonstrating ORCA robot (train.config [imitation_learning] safety_space)
train_episodes: 10000  # RL episodes (train.config [train] train_episodes)
sample_episodes: 1  # episodes per env per iteration (train.config sample_episodes): an iteration ends after sample_episodes x num_envs episodes
train_batches: 100  # SGD batches per sample_episodes episodes (train.config train_batches), so 100 batches per episode as CrowdNav
batch_size: 100  # pairs per SGD batch, imitation and RL (train.config [trainer] batch_size)
rl_learning_rate: 0.001  # learning rate of RL (train.config rl_learning_rate)
optimizer: sgd  # sgd (CrowdNav: crowd_nav/utils/trainer.py optim.SGD with momentum) | adam (RelationalGraphLearning's configs/icra_benchmark trainer.optimizer = 'Adam'; momentum unused)
momentum: 0.9  # SGD momentum (crowd_nav/utils/trainer.py: optim.SGD(..., momentum=0.9))
capacity: 100000  # replay memory of (state, value) pairs shared by imitation and RL, oldest overwritten (train.config capacity)
target_update_interval: 50  # episodes between copies of V into the target network (train.config target_update_interval)
epsilon_start: 0.5  # exploration rate at RL episode 0 (train.config epsilon_start)
epsilon_end: 0.1  # exploration rate from epsilon_decay episodes on (train.config epsilon_end)
epsilon_decay: 4000  # episodes of the linear decay (train.config epsilon_decay)
gamma: 0.9  # discount, applied as gamma^(dt v_pref) per step (policy.config [rl] gamma)
pair_pooling: nearest  # how V reads a state with several humans: nearest (the encoder's robot_feat; CADRL: the pair with the nearest human) | min (model/encoder=cadrl only: the minimum over humans of the pair values, CrowdNav's cadrl.py predict)
train_humans: null  # humans in the demonstration, training and validation envs: null = env.num_humans | an integer (CrowdNav trains and validates CADRL, multiagent_training = false, with 1); the test runs eval.humans
value_hidden: []  # hidden widths of the value MLP on robot_feat ([] = one linear layer); experiments set CrowdNav's / RGL's
rl_target: td  # RL regression target: td (CrowdNav: r + gamma^(dt v_pref) V_target(s') when the step is taken) | mc (navidiff: the stored episode's discounted return, as the imitation targets; docs/baselines.md § TD or Monte-Carlo targets)
store_timeouts: false  # true: timed-out RL episodes are stored too (rl_target=td bootstraps their last step, mc takes their discounted rewards); CrowdNav (false) stores success and collision episodes only
bootstrap_terminal: true  # true: the lookahead adds gamma^(dt v_pref) V(s') to propagated collisions and successes too (CrowdNav's predict); false: their value is the reward alone
val_episodes: 100  # validation episodes every train.eval_every iterations (train.config [env] val_size 100; CrowdNav validates every 1000 episodes)
best_by: success  # how validation picks policy_best.pt: success | return | trained (= return: value learning trains on the env reward; see conf/algo/sac.yaml)
best_success_tolerance: 0.01  # best_by=return / trained: success-rate drop below the first candidate a later candidate may have
test_policy: null  # the policy the final evaluation tests: null (train.test_policy) | last | best (policy_best.pt; CrowdNav keeps the last rl_model.pth)
