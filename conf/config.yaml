# Root config of navidiff. Compose with `make_env_config([...])` or `@hydra.main(config_name="config")`.
defaults:  # one option per group; override on the CLI with group=option
  - env: navistar  # simulator settings (conf/env/*.yaml), fills the `env` node = EnvConfig
  - reward: navistar  # reward terms (conf/reward/*.yaml), written into `env.reward`
  - policy: linear  # non-learned robot policy for recipes/evaluate.py (conf/policy/*.yaml)
  - model/encoder: star  # observation encoder of actor and critic (conf/model/encoder/*.yaml)
  - model/actor: gaussian  # policy head (conf/model/actor/*.yaml)
  - model/ph: none  # port-Hamiltonian stage between encoder and actor head: none | port_hamiltonian (conf/model/ph/*.yaml)
  - model/critic: value  # critic head, own encoder (conf/model/critic/*.yaml)
  - algo: ppo  # training algorithm and its hyperparameters (conf/algo/*.yaml, docs/training.md)
  - logger: csv  # training metrics sink: csv | wandb | none (conf/logger/*.yaml)
  - language: default  # language commands -> goal and preference (conf/language/default.yaml, docs/language.md)
  - _self_  # fields below override the groups above
  - experiment: null  # experiment=NAME applies conf/experiment/NAME.yaml (# @package _global_) last
  - sweep: null  # sweep=NAME (with -m) applies conf/sweep/NAME.yaml after the experiment: shared budget + sweeper params

seed: 0  # seed of the env generator (and of everything a recipe seeds); null draws a fresh one
device: cpu  # torch device of the simulator tensors: cpu, cuda, cuda:1, ...
dtype: float32  # simulator float precision: float32 or float64
batch_size: 1  # number of parallel envs B in one CrowdNavEnv (batch_size=(B,))
threads: 1  # torch intra-op threads (torch.set_num_threads); 1 is fastest for small batches on CPU
history: 6  # frames T kept by HistoryTransform under ("hist", key); 0 disables the history window
demo_episodes: 16  # episodes (parallel envs) rolled out by recipes/demo.py
checkpoint: null  # evaluate a saved policy (torch.save of a TensorDictModule) instead of `policy`
command: null  # a language command for recipes/navigate.py, e.g. "go to the kitchen and keep one metre from people"
navigate:  # recipes/navigate.py: the command run on test scenes (docs/language.md)
  episodes: 100  # test episodes (env.num_humans humans) run with the command's goal and preference
  gif: true  # also write an animated GIF of the first episode
eval:  # the evaluation protocol (navidiff.eval.evaluate; design.md section 5)
  episodes: 500  # test episodes per setting, from the test seed stream (episode i is the same whatever the batching)
  batch_size: null  # episodes stepped together (null: all of them); any value gives the same episodes and episodes.csv, smaller ones bound memory
  humans: [5, 10, 15]  # human counts of the settings (Table I columns)
  discomfort_dist: 0.25  # m, discomfort threshold of the metrics and of the social score
  gamma: 0.99  # discount of the reported return, exponent t * dt * v_pref (CrowdNav)
  bootstrap: 1000  # bootstrap resamples for the intervals of means
  bootstrap_seed: 0  # seed of the bootstrap resampling
  render_episodes: [0]  # test episodes drawn as trajectory figures per setting ([] for none)
  gif: false  # also write an animated GIF of the first rendered episode of each setting
  test_preference: [0.25, 0, 1.0]  # [social_distance m, passing_side, speed_fraction] of every test episode (the env default): every Table I row at the same preference, whatever it trained with; null: the env's own draw (its env.preference ranges)
  allow_config_mismatch: false  # checkpoint=...: a policy trained with another env.robot.kinematics, env.time_step, env.robot.v_pref, max_angular_speed, action_frame or history is refused (naming each field); true: warn and evaluate anyway
  speed_cap: null  # checkpoint=... of a DeployPolicy: null tests it as saved; none / deploy rebuilds it without / with the speed cap (speed_cap above; the report names it <name>_uncapped / <name>_capped where that differs from the saved policy), e.g. to test an uncapped run's policy.pt as a deploy-capped one
  select: null  # checkpoint=... of a DeployPolicy: null tests it as saved; none / preference rebuilds it without / with the preference selection (the `select` node's other fields; the report names it <name>_noselect / <name>_select where that differs from the saved policy)
  preferences: default  # default: Table I only (at test_preference); grid: recipes/evaluate.py also runs every point of preference_grid on the same test scenes (Table P: preferences.json, table_p.md)
  preference_grid:  # Table P's points (navidiff.eval.preferences; docs/metrics.md § Preference compliance)
    humans: [10]  # human counts Table P is evaluated at
    social_distance: [0.2, 0.4, 0.6]  # m, preferred robot-human gaps, each crossed with every side at full speed
    sides: [-1, 0, 1]  # passing sides: -1 left, 0 none, +1 right
    speed_fraction: [0.6, 0.8, 1.0]  # fractions of v_pref, each at default_distance with no side
    default_distance: 0.25  # m, the social distance of the speed points (the env default, conf/env/navistar.yaml)
output_dir: outputs  # root folder of single runs; multiruns go under multirun/
action_frame: robot  # learned holonomic policies command (vx, vy) with +x towards the goal, rotated to the world frame for the simulator | world
speed_cap: none  # none | deploy: a learned robot's command is capped at the preference's speed_fraction * v_pref wherever the trained policy runs (validation, evaluation, navigate.py, Planner), training collects uncapped | train: in the training env too (navidiff.envs.speed_cap; at full speed the cap is the simulator's own v_pref clip); deploy in experiment=navidiff
select:  # the deployed command chosen by the preference among the actor's proposals, wherever the trained policy runs deterministically (validation, evaluation, navigate.py, Planner, export); never in training's collection (navidiff.deploy.select; docs/models.md § Preference selection)
  mode: none  # none: the actor's own deterministic action | preference: the proposal of least predicted preference cost; preference in experiment=navidiff
  horizon: 3.0  # s, humans and robot extrapolated at constant velocity this far ahead
  rotations: [-1.2, -0.9, -0.6, -0.3, 0.3, 0.6, 0.9, 1.2]  # rad, the actor's action turned by each (proposals beside the diffusion actor's candidates)
  scales: [1.0]  # fractions of the action's speed, each crossed with every rotation (and the action itself)
  side_radius: 2.0  # m, centre distance within which a predicted pass counts: the side_compliance metric's 1.5 m plus 0.5 m for the prediction's error (on three NaviDIFF policies, 500 episodes per point: at 1.5 m 71.5-84.5 % of the passes on the requested side on two of them, at 2 m 93-99 % on all three: docs/metrics.md § Preference selection)
  w_side: 1.0  # cost per predicted pass on the side opposite the requested one (only where a side is requested)
  w_gap: 2.0  # cost per m of predicted surface gap short of the preferred social distance
  w_collision: 10.0  # cost of a predicted contact (gap < 0)
  w_deviation: 0.01  # cost per m/s of difference from the actor's own action (the actor's action wins ties)
side_habit_episodes: 0  # a pipeline with a `pretrain` stage and a side-mirrored actor: validation episodes (side +1 asked) on which the PPO stage's passing habit is read before fine-tuning; under half of the passes on the requested side -> model.actor.canonical_side swapped for the fine-tuning stage (navidiff.train.habit); 0 = keep; experiment=navidiff: 200
experiment_name: default  # names the training run folder and the policy in reports; experiment files set it
run_dir: ${output_dir}/${experiment_name}/seed${seed}  # training run folder: fixed by the command (no clock), so a rerun resumes
train:  # the training loop (navidiff.train.on_policy.run_ppo, docs/training.md)
  resume: true  # continue from <run_dir>/checkpoint.pt when it exists; false starts over in the same folder
  init_from: null  # path of a checkpoint.pt: start a new run from its actor/critic weights (fresh optimizer and counters); ignored when resuming
  max_iterations: null  # stop this invocation after N iterations (checkpoint kept, no final eval); rerun to continue
  checkpoint_every: 10  # iterations between atomic checkpoints (also written at the end); 0 = only at the end
  eval_every: 10  # iterations between validations on the validation seed stream; 0 disables
  eval_episodes: 50  # validation episodes (one batched env, fixed seeds, env.num_humans humans)
  final_eval: true  # evaluate the trained policy on the test protocol (eval.episodes x eval.humans) when training ends
  test_policy: last  # the policy that final evaluation tests: last (policy.pt) | best (policy_best.pt, the best validation success; policy.pt if the run never validated)
  progress: true  # tqdm bar with frames/s, training success rate, return and best validation success

hydra:  # Hydra's own settings
  run:  # single run
    dir: ${output_dir}/${now:%Y-%m-%d}/${now:%H-%M-%S}  # one folder per run
  sweep:  # --multirun
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}  # one folder per sweep
    subdir: ${hydra.job.num}  # one sub-folder per job of the sweep
  job:  # job settings
    chdir: false  # never chdir into the run dir: recipes write there explicitly, relative paths keep working
