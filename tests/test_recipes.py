"""Subprocess smoke of each recipe with tiny settings, checking what they write."""
from __future__ import annotations

import json
import platform
import subprocess
import sys

from conftest import REPO_ROOT as REPO
from navidiff.machine import cpu_model


def _run(*args: str, cwd=REPO) -> subprocess.CompletedProcess:
    out = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=300,
                         env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_demo_writes_consistent_report(tmp_path):
    out = _run("recipes/demo.py", "env=tiny", "demo_episodes=6", f"hydra.run.dir={tmp_path}")
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["episodes"] == 6 and metrics["humans"] == 3
    rates = [metrics[f"{k}_rate"] for k in ("success", "collision", "timeout")]
    assert abs(sum(rates) - 1.0) < 1e-6  # every episode ends in exactly one event
    assert 0 < metrics["mean_steps"] <= 20  # tiny: 5 s at 0.25 s
    png = (tmp_path / "trajectory.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert str(tmp_path / "metrics.json") in out.stdout  # the report path is printed
    assert (tmp_path / "config.yaml").exists()


def test_bench_env_prints_one_json_line_per_configuration():
    out = _run("recipes/bench_env.py", "--env", "tiny", "--batch", "1", "8", "--humans", "3",
               "--human-policy", "orca", "sf", "--steps", "5", "--warmup", "1", "--no-rvo2")
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    # by default ORCA runs on the env's backend and on the torch reference; social force once
    assert [(r["batch"], r["human_policy"], r["orca_backend"]) for r in lines] == [
        (1, "orca", "numba"), (1, "orca", "torch"), (1, "sf", None), (8, "orca", "numba"), (8, "orca", "torch"),
        (8, "sf", None)]
    assert not any("rvo2_scene_steps_per_s" in r for r in lines)
    for r in lines:
        assert {"batch", "humans", "human_policy", "threads", "device", "env_steps_per_s", "peak_rss_mb"} <= r.keys()
        assert r["env_steps_per_s"] > 0 and r["peak_rss_mb"] > 0 and r["humans"] == 3
        assert r["cpu"] == cpu_model() and r["cpu"]


def test_cpu_model_reads_cpuinfo_and_falls_back(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Test CPU @ 2.0GHz\nflags\t: fpu\n"
                    "processor\t: 1\nmodel name\t: Test CPU @ 2.0GHz\n")
    assert cpu_model(info) == "Test CPU @ 2.0GHz"
    assert cpu_model(tmp_path / "missing") == (platform.processor() or "unknown")
    (tmp_path / "empty").write_text("processor\t: 0\n")
    assert cpu_model(tmp_path / "empty") == (platform.processor() or "unknown")


def test_bench_train_baseline_compares_two_revisions_in_one_run():
    """--baseline HEAD: both trees run, alternating; the compare line is the ratio of the printed medians."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True)
    assert head.returncode == 0, head.stderr
    rev = head.stdout.strip()
    out = _run("recipes/bench_train.py", "--experiment", "demo", "--num-envs", "4", "--rollout-steps", "5",
               "--iterations", "1", "--warmup", "0", "--repeats", "2", "--baseline", rev, "--baseline-num-envs", "3",
               "--profile", "--override", "env=tiny", "env.num_humans=3",
               "--current-override", "model.critic.share_encoder=true")
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    runs, (cmp,) = [r for r in lines if "compare" not in r], [r for r in lines if "compare" in r]
    assert [r["revision"] for r in runs] == ["current", rev, "current", rev]
    shared = ["env=tiny", "env.num_humans=3"]
    assert [r["overrides"] for r in runs] == [shared + ["model.critic.share_encoder=true"], shared] * 2
    assert [r["num_envs"] for r in runs] == [4, 3, 4, 3] and all(r["rollout_steps"] == 5 for r in runs)
    for field in ("train", "collect", "update"):
        cur = sorted(r[f"{field}_frames_per_s"] for r in runs if r["revision"] == "current")
        base = sorted(r[f"{field}_frames_per_s"] for r in runs if r["revision"] == rev)
        assert cmp[f"{field}_ratio"] == round((sum(cur) / 2) / (sum(base) / 2), 3)  # medians of two runs
    assert cmp["layout_current"] == "4x5" and cmp["layout_baseline"] == "3x5"
    assert 0 < cmp["collect_share_current"] < 1 and 0 < cmp["collect_share_baseline"] < 1
    assert all(abs(r["collect_share"] + r["update_share"] - 1) < 2e-3 for r in runs if r["revision"] == "current")
    phases = {"collect", "gae", "loss_forward", "backward", "optimizer", "actor_forward", "actor_backward",
              "critic_forward", "critic_backward"}
    assert all(set(r["profile_seconds"]) == phases and min(r["profile_seconds"].values()) >= 0
               for r in runs if r["revision"] == "current")  # --profile: the current tree only
    assert not any("profile_seconds" in r for r in runs if r["revision"] == rev)


def test_bench_inference_prints_one_line_per_experiment_and_batch():
    out = _run("recipes/bench_inference.py", "--experiments", "navistar", "navistar_ph", "--batch", "2", "4",
               "--humans", "3", "--repeats", "2")
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert [(r["experiment"], r["batch"]) for r in lines] == [("navistar", 2), ("navistar", 4), ("navistar_ph", 2),
                                                               ("navistar_ph", 4)]
    for r in lines:
        assert r["humans"] == 3 and r["repeats"] == 2 and r["threads"] == 1 and r["cpu"] == cpu_model()
        assert 0 < r["ms_per_batch_median"] <= r["ms_per_batch_p90"]  # nearest-rank p90 of 2 runs is their max
        # us_per_env comes from the unrounded median: within the 0.005 ms rounding of the printed one
        assert abs(r["us_per_env"] - r["ms_per_batch_median"] * 1e3 / r["batch"]) <= 5.0 / r["batch"] + 0.005


def test_bench_planner_times_eager_and_exported_for_each_crowd_size():
    out = _run("recipes/bench_planner.py", "--people", "2", "6", "--calls", "4", "--warmup", "1", "--episode", "3",
               "--override", "env=tiny", "env.num_humans=3", "model/ph=port_hamiltonian")
    header, *rows = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert header["threads"] == 1 and header["cpu"] == cpu_model() and len(header["load_average"]) == 3
    assert [(r["people"], r["mode"]) for r in rows] == [(2, "eager"), (2, "exported"), (6, "eager"), (6, "exported")]
    for r in rows:  # a PH policy exports on its fast path (closed-form dH/dx)
        assert r["calls"] == 4 and r["slots"] == 4 and r["history"] == 6
        assert 0 < r["p50_ms"] <= r["p99_ms"] <= r["max_ms"] and r["mean_ms"] <= r["max_ms"]


def test_train_cfg_job_and_info_compose_every_experiment():
    """`recipes/train.py experiment=X --cfg job` prints X's composed config (the run-dir override the
    script adds must not land after Hydra's flags), and `--info config` works too."""
    import yaml

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    names = sorted(p.stem for p in (REPO / "conf" / "experiment").glob("*.yaml"))
    assert len(names) >= 11
    # the script's own path (its argument handling) on one experiment of each training family; every
    # experiment composed in-process (the same config tree; 14 processes cost ~100 s of CI on 2 cores)
    scripted = ["navidiff", "orca", "sarl_value"]
    env = {"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"}
    procs = {n: subprocess.Popen([sys.executable, "recipes/train.py", f"experiment={n}", "--cfg", "job"], cwd=REPO,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) for n in scripted}
    configs = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, (name, err[-2000:])
        configs[name] = yaml.safe_load(out)
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        for name in names:
            composed = OmegaConf.to_container(compose(config_name="config", overrides=[f"experiment={name}"]))
            if name in configs:
                assert composed == configs[name], name  # the script prints exactly the composed config
            configs[name] = composed
    for name, cfg in configs.items():
        assert cfg["experiment_name"] == name and cfg["run_dir"] == "${output_dir}/${experiment_name}/seed${seed}"
        assert "algo" in cfg and "env" in cfg and cfg["env"]["orca"]["backend"] == "auto"
    info = _run("recipes/train.py", "experiment=navistar", "--info", "config")
    assert "experiment_name: navistar" in info.stdout


def test_bench_planner_prints_machine_then_one_line_per_crowd_and_mode():
    out = _run("recipes/bench_planner.py", "--people", "2", "4", "--calls", "12", "--warmup", "2", "--episode", "5",
               "--modes", "eager", "exported", "--override", "model.encoder.d_model=16")
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert lines[0]["cpu"] == cpu_model() and lines[0]["threads"] == 1 and "load_average" in lines[0]
    rows = lines[1:]
    assert [(r["people"], r["mode"]) for r in rows] == [(2, "eager"), (2, "exported"), (4, "eager"), (4, "exported")]
    for r in rows:
        assert r["calls"] == 12 and r["policy"] == "navistar" and r["slots"] >= r["people"]
        assert 0 < r["p50_ms"] <= r["p99_ms"] <= r["max_ms"] and r["p50_ms"] <= r["max_ms"]


def test_bench_inference_prints_one_line_per_experiment_and_batch():
    out = _run("recipes/bench_inference.py", "--experiments", "navistar", "navidiff", "--batch", "2", "8",
               "--humans", "3", "--repeats", "2")
    rows = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert [(r["experiment"], r["batch"]) for r in rows] == [("navistar", 2), ("navistar", 8), ("navidiff", 2),
                                                             ("navidiff", 8)]
    for r in rows:
        assert r["humans"] == 3 and r["repeats"] == 2 and r["cpu"] == cpu_model()
        assert 0 < r["ms_per_batch_median"] <= r["ms_per_batch_p90"]
        assert abs(r["us_per_env"] - 1e3 * r["ms_per_batch_median"] / r["batch"]) < 0.02 * r["us_per_env"] + 0.01


def test_label_recipe_serves_answers_one_query_over_http_and_stops_on_ctrl_c(tmp_path):
    """recipes/label.py's main(): demo queries, the server up on a free port, one query fetched and answered
    over HTTP (stored as a human label), then SIGINT stops it cleanly, even when the process started with
    SIGINT ignored (as a parent that ignores it, or a shell's background job, passes it on)."""
    import signal
    import sqlite3
    import urllib.request

    store = tmp_path / "labels.sqlite"
    proc = subprocess.Popen([sys.executable, "recipes/label.py", "--store", str(store), "--make-demo-queries", "2",
                             "--port", "0", "--quiet"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))  # inherited "ignore"
    try:
        assert proc.stdout.readline().startswith(f"added 2 demo queries to {store}")
        line = proc.stdout.readline()
        assert line.startswith("labelling page: http://127.0.0.1:"), line
        url = line.split()[2].rstrip("/")
        query = json.loads(urllib.request.urlopen(f"{url}/api/query", timeout=30).read())
        assert query["remaining"] == 2 and len(query["left"]) == len(query["right"]) > 0
        body = json.dumps({"query_id": query["query_id"], "choice": "right", "annotator": "ada"}).encode()
        req = urllib.request.Request(f"{url}/api/answer", data=body, headers={"Content-Type": "application/json"})
        reply = json.loads(urllib.request.urlopen(req, timeout=30).read())
        assert reply["answered"] == query["query_id"] and reply["remaining"] == 1
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "stopped" in out, err[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
    with sqlite3.connect(store) as db:
        rows = db.execute("SELECT query_id, pref, teacher FROM labels").fetchall()
    assert rows == [(query["query_id"], 1.0, "human:ada")]


def test_bench_env_compares_orca_backends_and_rvo2_in_one_run():
    out = _run("recipes/bench_env.py", "--env", "tiny", "--batch", "4", "--humans", "3", "--orca-backend", "torch",
               "numba", "--steps", "3", "--warmup", "1", "--rvo2", "--override", "env.circle_radius=3.0")
    rows = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert [r["orca_backend"] for r in rows] == ["torch", "numba"]
    assert rows[0]["rvo2_scene_steps_per_s"] > 0 and "rvo2_scene_steps_per_s" not in rows[1]  # RVO2 timed once
    for r in rows:
        assert r["env_steps_per_s"] > 0
        assert r["overrides"] == ["env.circle_radius=3.0"]


def test_bench_value_projects_the_rl_phase_from_its_timings():
    """One line per thread count; the projection is train_episodes x (collection per episode + train_batches
    per episode x batch time), from the printed (rounded) figures."""
    out = _run("recipes/bench_value.py", "--experiment", "sarl_value", "--threads", "1", "--fill", "1",
               "--iterations", "1", "--batches", "3", "--override", "env=tiny", "env.num_humans=3", "algo.num_envs=4",
               "algo.train_episodes=40", "algo.train_batches=5", "algo.batch_size=8")
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert len(lines) == 1 and "error" not in lines[0], lines
    r = lines[0]
    assert (r["experiment"], r["threads"], r["humans"], r["num_envs"], r["batch_size"]) == ("sarl_value", 1, 3, 4, 8)
    assert r["episodes_timed"] >= 4 and r["memory_rows"] >= 8 and r["batches_timed"] == 3  # an iteration: 4 episodes
    assert r["collect_s_per_episode"] > 0 and r["batch_ms"] > 0
    assert abs(r["projected_rl_collect_s"] - 40 * r["collect_s_per_episode"]) <= 0.5 + 40 * 5e-6
    assert abs(r["projected_rl_sgd_s"] - 40 * 5 * r["batch_ms"] / 1000) <= 0.5 + 200 * 5e-7
    assert abs(r["projected_rl_s"] - r["projected_rl_collect_s"] - r["projected_rl_sgd_s"]) <= 1
    assert r["cpu"] == cpu_model()


def test_bench_value_rejects_a_count_below_one():
    out = subprocess.run([sys.executable, "recipes/bench_value.py", "--threads", "1", "--fill", "0"], cwd=REPO,
                         capture_output=True, text=True, timeout=60, env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode != 0 and "--fill=0: must be a positive integer" in out.stderr
