"""Cluster launchers (conf/hydra/launcher/*.yaml, docs/cluster.md).

* every launcher config composes with ``hydra/launcher=<name>`` and carries the fields docs/cluster.md names;
* the Slurm one renders the sbatch script it promises (partition, cores, memory, time, array throttle), without Slurm;
* two tiny ``recipes/evaluate.py`` jobs run end to end through the local submitit launcher and through the Ray
  launcher on a local Ray instance, each in a subprocess.

Needs hydra-submitit-launcher and submitit (the ``dev`` extra) and hydra-ray-launcher with ray (the ``ray`` extra,
which ``make test`` installs).
"""
from __future__ import annotations

import json
import os
import pickle
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import submitit
from hydra import compose, initialize_config_dir
from hydra.core.utils import JobReturn, JobStatus
from hydra.errors import ConfigCompositionException
from hydra.utils import get_class
from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf
from omegaconf import OmegaConf
from submitit.slurm.slurm import _make_sbatch_string

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
LAUNCHER_DIR = CONF / "hydra" / "launcher"

# Our files share their names with the plugins' ConfigStore entries, so Hydra 1.3 validates them against the
# plugins' dataclasses and emits its "automatic schema matching is deprecated" UserWarning; that is expected.
SCHEMA_WARNING = r"ignore:\s*'hydra/launcher/[a-z_]+' is validated against ConfigStore schema with the same name:UserWarning"

SUBMITIT_FIELDS = {"_target_", "submitit_folder", "timeout_min", "cpus_per_task", "gpus_per_node", "tasks_per_node",
                   "nodes", "name"}
FIELDS = {
    "submitit_slurm": SUBMITIT_FIELDS | {"partition", "mem_gb", "array_parallelism", "max_num_timeout",
                                         "signal_delay_s", "account", "qos", "additional_parameters", "setup"},
    "submitit_local": SUBMITIT_FIELDS,
}


def _compose(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base=None, job_name="train"):
        return compose("config", overrides=[f"hydra/launcher={name}", *overrides], return_hydra_config=True)


def test_every_launcher_is_documented() -> None:
    names = sorted(p.stem for p in LAUNCHER_DIR.glob("*.yaml"))
    assert {"ray", "submitit_local", "submitit_slurm"} <= set(names)
    doc = (REPO / "docs" / "cluster.md").read_text()
    for name in names:
        assert f"hydra/launcher={name}" in doc, name


@pytest.mark.filterwarnings(SCHEMA_WARNING)
@pytest.mark.parametrize("name", sorted(FIELDS))
def test_submitit_launcher_composes(name: str) -> None:
    cfg = _compose(name, "hydra.sweep.dir=/tmp/sweep")
    launcher = cfg.hydra.launcher
    assert FIELDS[name] <= set(launcher), FIELDS[name] - set(launcher)
    own = OmegaConf.to_container(OmegaConf.load(LAUNCHER_DIR / f"{name}.yaml"))
    composed = OmegaConf.to_container(launcher)
    assert {k: composed[k] for k in own} == own  # the file's values survive composition (the schema only adds defaults)
    assert get_class(launcher._target_).__name__ == ("SlurmLauncher" if name == "submitit_slurm" else "LocalLauncher")
    assert launcher.submitit_folder == "/tmp/sweep/.submitit/%j"  # inside the sweep folder
    assert launcher.name == "train"
    if name == "submitit_local":
        assert launcher.gpus_per_node == 0


@pytest.mark.filterwarnings(SCHEMA_WARNING)
def test_slurm_fields_override_on_the_command_line() -> None:
    cfg = _compose("submitit_slurm", "hydra.launcher.partition=gpu", "hydra.launcher.gpus_per_node=1",
                   "hydra.launcher.timeout_min=30")
    assert (cfg.hydra.launcher.partition, cfg.hydra.launcher.gpus_per_node, cfg.hydra.launcher.timeout_min) == ("gpu", 1, 30)
    with pytest.raises(ConfigCompositionException):  # validated against the plugin's SlurmQueueConf: typos are errors
        _compose("submitit_slurm", "hydra.launcher.partiton=gpu")


@pytest.mark.filterwarnings(SCHEMA_WARNING)
def test_slurm_config_renders_sbatch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Map the composed config to submitit exactly as the plugin's launch() does, and render the sbatch script."""
    fake_bin = tmp_path / "bin"  # SlurmExecutor only checks that srun is on PATH
    fake_bin.mkdir()
    (fake_bin / "srun").write_text("#!/bin/sh\nexit 1\n")
    (fake_bin / "srun").chmod(stat.S_IRWXU)
    monkeypatch.setenv("PATH", f"{fake_bin}{os.pathsep}{os.environ['PATH']}")
    cfg = _compose("submitit_slurm", "hydra.launcher.partition=gpu", f"hydra.sweep.dir={tmp_path / 'sweep'}")
    params = OmegaConf.to_container(cfg.hydra.launcher, resolve=True)
    params.pop("_target_")  # hydra.utils.instantiate consumes it
    executor = submitit.AutoExecutor(folder=params.pop("submitit_folder"), cluster="slurm",
                                     slurm_max_num_timeout=params.pop("max_num_timeout"))
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})  # rejects unknown keys
    text = _make_sbatch_string(command="python recipes/train.py", folder=executor._executor.folder, map_count=3,
                               **executor._executor.parameters)
    for line in ("#SBATCH --partition=gpu", "#SBATCH --cpus-per-task=2", "#SBATCH --mem=8GB", "#SBATCH --time=720",
                 "#SBATCH --array=0-2%3", "#SBATCH --job-name=train", "#SBATCH --signal=USR2@120",
                 f"#SBATCH --output={tmp_path / 'sweep'}/.submitit/%A_%a/%A_%a_0_log.out"):
        assert line in text, (line, text)
    assert "gpus-per-node" not in text  # null requests no GPU
    assert executor._executor.max_num_timeout == 3


@pytest.mark.filterwarnings(SCHEMA_WARNING)
def test_ray_launcher_config() -> None:
    """The file follows the plugin's RayLauncherConf (Hydra validates it against that schema when composing)."""
    own = OmegaConf.load(LAUNCHER_DIR / "ray.yaml")
    assert own._target_ == "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher"
    assert set(own) == {"_target_", "ray"}  # RayLauncher.__init__(ray) takes nothing else
    assert set(own.ray) == {"init", "remote"}  # RayConf
    assert own.ray.init.address is None  # null = start a local Ray
    assert OmegaConf.to_container(own.ray.remote) == {"num_cpus": 1, "num_gpus": 0}
    cfg = _compose("ray", "hydra.launcher.ray.init.address=auto")
    assert cfg.hydra.launcher._target_ == own._target_
    assert cfg.hydra.launcher.ray.init.address == "auto"
    assert OmegaConf.to_container(cfg.hydra.launcher.ray.remote) == {"num_cpus": 1, "num_gpus": 0}


def _two_job_sweep(tmp_path: Path, launcher: str, *overrides: str, env: dict[str, str] | None = None
                   ) -> tuple[Path, str]:
    """`recipes/evaluate.py -m hydra/launcher=<launcher> ... seed=0,1` on env=tiny in a subprocess: checks each
    job's report (its own seed, 4 episodes) and returns the sweep folder and the command's output."""
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(REPO / "recipes" / "evaluate.py"), "-m", f"hydra/launcher={launcher}",
           "policy=linear", "env=tiny", "eval.episodes=4", "eval.humans=[2]", "eval.bootstrap=10",
           "eval.render_episodes=[]", "threads=1", "seed=0,1", f"hydra.sweep.dir={sweep}", *overrides]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=240,
                          env={**os.environ, **(env or {})})
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    seeds = []
    for num in (0, 1):
        job = sweep / str(num)
        metrics = json.loads((job / "metrics.json").read_text())
        assert metrics["episodes_per_setting"] == 4 and metrics["humans"] == [2]
        assert (job / "table.md").exists() and (job / ".hydra" / "overrides.yaml").exists()
        seeds.append(metrics["config"]["seed"])
        assert OmegaConf.load(job / "config.yaml").seed == seeds[-1]
    assert seeds == [0, 1]
    return sweep, output


def test_two_jobs_through_local_submitit(tmp_path: Path) -> None:
    """`recipes/evaluate.py -m hydra/launcher=submitit_local ... seed=0,1`: two jobs, each in its own process."""
    sweep, output = _two_job_sweep(tmp_path, "submitit_local", "hydra.launcher.timeout_min=4")
    assert "Submitit 'local' sweep output dir" in output

    results = sorted((sweep / ".submitit").glob("*/*_result.pkl"))
    assert len(results) == 2, sorted(p.name for p in (sweep / ".submitit").rglob("*"))
    returns = []
    for path in results:
        with path.open("rb") as f:
            outcome, value = pickle.load(f)
        assert outcome == "success", value
        assert isinstance(value, JobReturn) and value.status is JobStatus.COMPLETED
        returns.append(value)
        log_out = path.with_name(path.name.replace("_result.pkl", "_log.out")).read_text()
        assert "Job completed successfully" in log_out
        assert path.with_name(path.name.replace("_result.pkl", "_log.err")).exists()
    assert sorted(r.hydra_cfg.hydra.job.num for r in returns) == [0, 1]
    assert sorted(r.cfg.seed for r in returns) == [0, 1]
    assert len({p.parent.name for p in results}) == 2  # two separate submitit jobs (own processes, own job ids)


def test_two_jobs_through_local_ray(tmp_path: Path) -> None:
    """`recipes/evaluate.py -m hydra/launcher=ray ... seed=0,1` on a local Ray (started and stopped by the command):
    both jobs ran as Ray tasks in worker processes, and each wrote its own report."""
    # Ray starts its workers at niceness 15: beside a training on the same cores they would wait for minutes
    sweep, output = _two_job_sweep(tmp_path, "ray", "+hydra.launcher.ray.init.num_cpus=2",
                                   "+hydra.launcher.ray.init.include_dashboard=false", env={"RAY_worker_niceness": "0"})
    assert "Ray Launcher is launching 2 jobs" in output and "Started a local Ray instance" in output
    # Ray prefixes a task's output with "(_run_job pid=N)": each job's report line names the worker that ran it
    reports = re.findall(r"\(_run_job pid=(\d+)\)\S*\s+report: (\S+)", output)
    assert sorted(Path(path).parent.name for _, path in reports) == ["0", "1"], output[-3000:]
    assert sorted(Path(path) for _, path in reports) == [sweep / "0" / "metrics.json", sweep / "1" / "metrics.json"]
