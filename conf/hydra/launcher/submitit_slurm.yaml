# @package hydra.launcher
# Slurm launcher (hydra-submitit-launcher, `pip install -e '.[distributed]'`): every job of a `-m` sweep is one task
# of a Slurm job array.  Select it on the command line and override any field there, e.g.
#   python recipes/train.py -m hydra/launcher=submitit_slurm hydra.launcher.partition=gpu experiment=navistar seed=0,1,2
# This file shares its name with the plugin's ConfigStore entry, so Hydra validates it against the plugin's
# SlurmQueueConf (unknown keys are errors, omitted ones take the plugin's defaults) and warns once that this
# "automatic schema matching" is deprecated; the file sets `_target_` and every field it relies on itself, so it
# also works without that matching.  Options: hydra_plugins/hydra_submitit_launcher/config.py, docs/cluster.md.
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher  # the plugin's Slurm launcher class
submitit_folder: ${hydra.sweep.dir}/.submitit/%j  # sbatch scripts, pickles and logs (%j = Slurm job id), inside the sweep folder
name: ${hydra.job.name}  # Slurm job name (the recipe: train, evaluate)
partition: null  # Slurm partition (sbatch --partition); null = the cluster's default; e.g. hydra.launcher.partition=gpu
account: null  # Slurm account to charge (sbatch --account); null = your default
qos: null  # quality of service (sbatch --qos); null = the partition's default
nodes: 1  # nodes per job: the recipes are single-process
tasks_per_node: 1  # processes per job: one recipe run
cpus_per_task: 2  # CPU cores per job; the simulator is fastest at threads=1, the 2nd core serves data loading and logging
gpus_per_node: null  # GPUs per job; null requests none (the pinned torch is a CPU build); set 1 with device=cuda and a CUDA torch
mem_gb: 8  # memory per job in GB (a CPU-sized PPO run needs ~2 GB; RLHF + SAC replay buffers more)
timeout_min: 720  # wall-clock limit per job in minutes; past it the job checkpoints and is requeued (max_num_timeout)
signal_delay_s: 120  # seconds before the limit at which Slurm signals the job so submitit can requeue it
max_num_timeout: 3  # requeues after hitting timeout_min (preemptions are requeued regardless); run_dir resumes from checkpoint.pt
array_parallelism: 16  # at most this many jobs of the sweep's array run at once (sbatch --array=...%N)
additional_parameters: {}  # any other sbatch option, e.g. {mail-type: END, mail-user: me@example.org}
setup: null  # shell lines run in the sbatch script before the job, e.g. ['module load python/3.11', 'source .venv/bin/activate']
