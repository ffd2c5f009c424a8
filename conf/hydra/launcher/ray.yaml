# @package hydra.launcher
# Ray launcher (hydra-ray-launcher, `pip install -e '.[ray]'`, which pulls ray): every job of a `-m` sweep is
# a Ray task, on a local Ray instance or on a running cluster.  Select it with
#   python recipes/train.py -m hydra/launcher=ray hydra.launcher.ray.init.address=auto sweep=ablation
# Run end to end on a local Ray by tests/test_launchers.py (make test installs the ray extra); the fields follow the plugin's RayLauncherConf
# (hydra_plugins/hydra_ray_launcher/_config.py): ray.init = keyword arguments of ray.init(), ray.remote = keyword
# arguments of ray.remote() for each job.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher  # the plugin's Ray launcher class
ray:  # RayConf
  init:  # ray.init(**init)
    address: null  # null starts a local Ray on this machine; auto joins the running cluster; ray://HOST:10001 a remote one
  remote:  # ray.remote(**remote) for every job
    num_cpus: 1  # CPU cores reserved per job (the simulator is fastest at threads=1)
    num_gpus: 0  # GPUs reserved per job; set 1 with device=cuda and a CUDA torch
