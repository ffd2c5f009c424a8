# @package hydra.launcher
# Local submitit launcher (hydra-submitit-launcher, `pip install -e '.[distributed]'`): every job of a `-m` sweep
# runs in its own subprocess on this machine, with submitit's logs, pickles and timeout handling, the way the Slurm
# launcher runs them on a cluster (a dry run of a Slurm sweep without a cluster).  Select it with
#   python recipes/evaluate.py -m hydra/launcher=submitit_local policy=orca,linear
# This file shares its name with the plugin's ConfigStore entry, so Hydra validates it against the plugin's
# LocalQueueConf and warns that this "automatic schema matching" is deprecated; `_target_` and the fields below make
# it work without that matching as well.  The plugin has no array_parallelism for the local executor: all jobs of the
# sweep start at once, so keep local sweeps as small as the machine's cores (or use the default basic launcher).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher  # the plugin's local launcher class
submitit_folder: ${hydra.sweep.dir}/.submitit/%j  # job pickles and logs (%j = local job id), inside the sweep folder
name: ${hydra.job.name}  # job name (the recipe: train, evaluate)
nodes: 1  # must be 1 for the local executor
tasks_per_node: 1  # processes per job: one recipe run
cpus_per_task: 1  # CPU cores per job (informational for the local executor; set threads= for torch)
gpus_per_node: 0  # GPUs per job: 0 hides the GPUs (CUDA_VISIBLE_DEVICES=''); set 1 with device=cuda
timeout_min: 60  # wall-clock limit per job in minutes; the job is killed past it
