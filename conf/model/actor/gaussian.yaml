# Gaussian policy: MLP on robot_feat -> loc, scale; TanhNormal squashed into the env's action box.
# make_actor(cfg.model, env) builds encoder + head; the box and the observation keys come from the env.
_target_: navidiff.models.factory.make_gaussian_actor  # builder returning the ProbabilisticActor
hidden: [256, 256]  # hidden widths of the head MLP
activation: tanh  # hidden activation of the head MLP: tanh, relu, elu, silu
state_dependent_scale: true  # scale from the MLP; false: a learned state-independent (2,) parameter
init_scale: 1.0  # pre-tanh std at initialisation (NaviSTAR's Gaussian starts at std 1)
min_scale: 0.01  # floor of the pre-tanh std
max_scale: null  # ceiling of the pre-tanh std, scale = min + (max - min) sigmoid(raw + bias); null: min + softplus(raw + bias), unbounded (a ceiling of 1.5 was tried, docs/training.md § Learning curves)
loc_bound: 3.0  # |pre-tanh loc| <= loc_bound (tanh(3) = 0.995): keeps draws away from tanh saturation
default_interaction_type: deterministic  # outside set_exploration_type: deterministic (= mode, squashed median) or random
side_mirror: false  # true: side -1 requests are run in the reflected frame (y -> -y) where they read as +1, and the action reflected back, so that one passing habit serves both sides (navidiff.models.mirror; docs/models.md § Side mirror)
canonical_side: 1  # with side_mirror: 1 runs side -1 requests reflected, -1 side +1 requests (the networks read every request as +1 either way); the pipeline sets -1 after a PPO stage whose habit passes on the other side (side_habit_episodes, docs/models.md § Side mirror)
