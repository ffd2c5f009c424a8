# Leapfrog diffusion actor (model_design.md sections 4.3 and 5; docs/models.md): the initializer maps
# (anchor, robot_feat) to mu, log-variance and K candidates at the leap step, `leap` deterministic denoising steps
# conditioned on robot_feat and I_C refine them, and the policy is a uniform mixture of tanh-Gaussians over the K
# candidates (exact log-prob, pathwise rsample; deterministic action = medoid candidate). Works with ClipPPOLoss and SACLoss.
_target_: navidiff.models.factory.make_diffusion_actor  # builder returning the ProbabilisticActor
candidates: 20  # K (the paper's T): candidate actions = mixture components
steps: 100  # diffusion steps of the beta schedule
beta_start: 1.0e-4  # first beta of the linear schedule (LED)
beta_end: 5.0e-2  # last beta of the linear schedule (LED)
leap: 5  # kappa: the initializer jumps to step kappa, then kappa deterministic denoising steps
hidden: 128  # width of the denoiser (epsilon network) layers and of the initializer's MLPs (design: 256; 128 is ~3x cheaper on CPU; 64 is another 1.3x per PPO update, measured with 3 epochs in docs/training.md § Speed: a lower social score)
time_embed: 16  # width of the sinusoidal step embedding
noise_scale: 0.0  # reverse-step noise (LED: 1e-5); 0 keeps the candidates a deterministic function of the state
cond_width: 16  # width of the per-static-obstacle features pooled into I_C (mean and max)
scale_hidden: [64]  # hidden widths of the MLP giving the mixture's per-dimension pre-tanh std from robot_feat
init_scale: 0.5  # pre-tanh std of every component at initialisation
min_scale: 0.01  # floor of the pre-tanh std
max_scale: null  # ceiling of the pre-tanh std (ScaleMap, as the gaussian actor); null: unbounded softplus
eps_loss_coeff: 1.0  # weight of the auxiliary epsilon-MSE loss on the collected policy actions (the box sample the env received; Diffusion-QL / DIPO style); 0 = off
default_interaction_type: deterministic  # outside set_exploration_type: deterministic (medoid) or random
init_reads_cond: false  # true: the LED initializer (mu, log-variance, C) reads I_C as well as robot_feat (the denoiser always does); true in experiment=navidiff (measured on Table P: docs/models.md)
side_mirror: false  # true: side -1 requests are run in the reflected frame (y -> -y) where they read as +1, and the action reflected back, so that one passing habit serves both sides (navidiff.models.mirror; docs/models.md § Side mirror)
canonical_side: 1  # with side_mirror: 1 runs side -1 requests reflected, -1 side +1 requests (the networks read every request as +1 either way); the pipeline sets -1 after a PPO stage whose habit passes on the other side (side_habit_episodes, docs/models.md § Side mirror)
pref_norm: false  # true: I_C carries the preference as (p - [0.4 m, 0, 0.8]) / [0.2 m, 1, 0.2] (Table P's grid spans [-1, 1] on each column) instead of raw; the PH layer and the rewards read it raw either way (navidiff.models.condition)
