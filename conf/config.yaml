# Root config of navidiff. Compose with `make_env_config([...])` or `@hydra.main(config_name="config")`.
defaults:  # one option per group; override on the CLI with group=option
  - env: navistar  # simulator settings (conf/env/*.yaml), fills the `env` node = EnvConfig
  - reward: navistar  # reward terms (conf/reward/*.yaml), written into `env.reward`
  - policy: linear  # non-learned robot policy for recipes/evaluate.py (conf/policy/*.yaml)
  - _self_  # fields below override the groups above

seed: 0  # seed of the env generator (and of everything a recipe seeds); null draws a fresh one
device: cpu  # torch device of the simulator tensors: cpu, cuda, cuda:1, ...
dtype: float32  # simulator float precision: float32 or float64
batch_size: 1  # number of parallel envs B in one CrowdNavEnv (batch_size=(B,))
threads: 1  # torch intra-op threads (torch.set_num_threads); 1 is fastest for small batches on CPU
history: 6  # frames T kept by HistoryTransform under ("hist", key); 0 disables the history window
demo_episodes: 16  # episodes (parallel envs) rolled out by recipes/demo.py
checkpoint: null  # evaluate a saved policy (torch.save of a TensorDictModule) instead of `policy`
eval:  # the evaluation protocol (navidiff.eval.evaluate; design.md section 5)
  episodes: 500  # test episodes per setting, all batched in one env seeded from the test stream
  humans: [5, 10, 15]  # human counts of the settings (Table I columns)
  discomfort_dist: 0.25  # m, discomfort threshold of the metrics and of the social score
  gamma: 0.99  # discount of the reported return, exponent t * dt * v_pref (CrowdNav)
  bootstrap: 1000  # bootstrap resamples for the intervals of means
  bootstrap_seed: 0  # seed of the bootstrap resampling
  render_episodes: [0]  # test episodes drawn as trajectory figures per setting ([] for none)
  gif: false  # also write an animated GIF of the first rendered episode of each setting
output_dir: outputs  # root folder of single runs; multiruns go under multirun/

hydra:  # Hydra's own settings
  run:  # single run
    dir: ${output_dir}/${now:%Y-%m-%d}/${now:%H-%M-%S}  # one folder per run
  sweep:  # --multirun
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}  # one folder per sweep
    subdir: ${hydra.job.num}  # one sub-folder per job of the sweep
  job:  # job settings
    chdir: false  # never chdir into the run dir: recipes write there explicitly, relative paths keep working
