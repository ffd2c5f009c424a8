"""Training: config groups, deploy-time observation window, CSV / checkpoint I/O, recipe smoke + resume."""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule

from navidiff import keys
from navidiff.envs.factory import make_env
from navidiff.envs.transforms import hist_key
from navidiff.eval.evaluate import TEST_SEED_BASE, load_policy
from navidiff.eval.rollout import rollout_events
from navidiff.models.factory import make_eps_aux_loss
from navidiff.objectives.ppo import frames_per_batch
from navidiff.deploy import ObservationHistory, make_deploy_policy
from navidiff.train.checkpoint import atomic_save, checkpoint_digest, load_checkpoint, warm_start
from navidiff.train.logging import CSVWriter, make_logger
from navidiff.models.factory import actor_encoder
from navidiff.train.loop import VALIDATION_SEED_BASE, make_models, make_train_env, final_policy_file, validation_seed
from navidiff.train.on_policy import make_collector, make_loss, make_optimizer, update

from conftest import REPO_ROOT

CONF = REPO_ROOT / "conf"
GROUPS = {g: sorted(p.stem for p in (CONF / g).glob("*.yaml")) for g in ("algo", "logger", "experiment", "model/ph", "sweep")}
SMALL = ["env=tiny", "env.num_humans=3", "++algo.num_envs=4", "++algo.rollout_steps=5", "threads=1"]
FRAME_KEYS = (keys.ROBOT_RC, keys.AGENTS_RC, keys.AGENT_MASK, keys.AGENT_IS_STATIC)


def _compose(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def test_groups_are_complete() -> None:
    assert GROUPS == {"algo": ["none", "ppo", "rlhf", "rlhf_ppo", "sac", "value"], "logger": ["csv", "none", "wandb"],
                      "model/ph": ["none", "port_hamiltonian"], "sweep": ["ablation", "table1"],
                      "experiment": ["cadrl", "cadrl_value", "demo", "dsrnn", "navidiff", "navistar", "navistar_diff",
                                     "navistar_ph", "orca", "rgl", "rgl_value", "sarl", "sarl_value", "social_force"]}


def test_seed_streams_are_disjoint() -> None:
    assert 0 < VALIDATION_SEED_BASE and validation_seed(15) < TEST_SEED_BASE


@pytest.mark.parametrize("option", [(g, o) for g, opts in GROUPS.items() for o in opts], ids=lambda x: "=".join(x))
def test_every_option_composes_and_instantiates(option, tmp_path, monkeypatch) -> None:
    """Each option on env=tiny: env, actor, critic, loss, optimizer, one PPO update, the logger."""
    monkeypatch.setenv("WANDB_MODE", "disabled")
    group, name = option
    cfg = _compose([f"{group}={name}", *SMALL, f"run_dir={tmp_path}"])
    if group == "experiment":
        base = name.removesuffix("_value")
        encoder = base if base in ("cadrl", "sarl", "rgl", "dsrnn") else "star"
        assert cfg.experiment_name == name and cfg.model.encoder._target_.endswith(f"make_{encoder}_encoder")
    if cfg.algo.name == "value":  # CrowdNav's value learning (tests/test_value.py): one V-learning iteration
        from navidiff.train.value import make_value_learner

        learner = make_value_learner(OmegaConf.merge(cfg, {"algo": {"train_batches": 2, "batch_size": 8}}))
        row = learner.iteration({"iteration": 0, "frames": 0, "episodes": 0, "updates": 0})
        assert row["episodes"] >= 4 and all(torch.isfinite(p).all() for p in learner.net.parameters())
        return
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    if cfg.algo.name == "none":  # ORCA / social force rows: evaluation only, through the pipeline entry
        from navidiff.train.pipeline import run_training

        small = OmegaConf.merge(cfg, {"eval": {"episodes": 2, "humans": [2], "bootstrap": 5, "render_episodes": []}})
        result = run_training(small)
        metrics = json.loads((tmp_path / "metrics.json").read_text())
        assert result["finished"] and metrics["episodes_per_setting"] == 2 and metrics["humans"] == [2]
        return
    if cfg.algo.name not in ("ppo", "rlhf_ppo"):  # SAC / RLHF on SAC: one off-policy update on a collected batch
        _sac_step(cfg, env, actor)
        return
    loss, gae = make_loss(cfg, actor, critic)
    shared = {id(p) for p in critic.parameters()} & {id(p) for p in actor.parameters()}
    # experiment=navistar and those built on it share the actor's encoder with the critic (any encoder class)
    assert bool(shared) == bool(cfg.model.critic.get("share_encoder", False))
    assert shared == {id(p) for p in actor_encoder(actor).parameters()} or not shared
    optim = make_optimizer(cfg.algo, loss)
    collector = make_collector(env, actor, cfg.algo, frames_per_batch(cfg.algo))
    batch = next(iter(collector))
    collector.shutdown()
    aux = make_eps_aux_loss(actor)
    stats = update(batch, loss, gae, optim, cfg.algo, torch.Generator().manual_seed(0), aux)
    diffusion = cfg.model.actor._target_.endswith("make_diffusion_actor")
    assert (aux is not None) == diffusion and ("loss_eps" in stats) == diffusion
    assert (keys.PH_ACTION in batch.keys()) == cfg.model.ph._target_.endswith("make_port_hamiltonian")
    assert batch.numel() == 20 and all(torch.isfinite(torch.tensor(v)) for v in stats.values())
    logger = make_logger(cfg.logger, tmp_path, cfg)
    logger.log({"iteration": 1, **stats}, step=1)
    logger.close()
    assert (tmp_path / "train.csv").exists() == bool(cfg.logger.csv)


def _sac_step(cfg, env, actor) -> None:
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from navidiff.train.off_policy import check_sac, make_qvalue, make_sac_loss, sac_update

    from navidiff.train.anchor import PolicyAnchor

    check_sac(cfg.algo, pretrained=True)  # the fresh actor stands in for a pre-trained one
    algo = cfg.algo
    anchor = (PolicyAnchor(actor, actor, float(algo.anchor_coeff), algo.anchor_bound, float(algo.anchor_lr))
              if algo.get("anchor_coeff", 0) else None)  # algo=rlhf anchors by default
    qvalue = make_qvalue(cfg, env)
    loss, target = make_sac_loss(cfg.algo, actor, qvalue)
    optims = {"actor": torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-3),
              "qvalue": torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=1e-3),
              "alpha": torch.optim.Adam([loss.log_alpha], lr=1e-3)}
    collector = make_collector(env, actor, cfg.algo, 20)  # SMALL adds rollout_steps 5 to any algo
    batch = next(iter(collector))
    collector.shutdown()
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
    rb.extend((anchor.label(batch) if anchor is not None else batch).reshape(-1))
    before = loss.log_alpha.detach().clone()
    stats = sac_update(loss, optims, rb.sample(), True, 10.0, anchor)
    if anchor is not None:  # the actor is still its own copy: the anchor term is 0
        assert stats["anchor_rms"] < 1e-6 and stats["loss_anchor"] < 1e-9  # float rounding between batch sizes
    target.step()
    for k in ("loss_qvalue", "loss_actor", "loss_alpha", "grad_norm_actor", "grad_norm_qvalue"):
        assert math.isfinite(stats[k]), k
    assert stats["grad_norm_actor"] > 0 and not torch.equal(before, loss.log_alpha.detach())


def test_observation_history_matches_env_transforms() -> None:
    """The deploy-time window equals the training env's transforms, step by step and after resets."""
    cfg = _compose(["env=tiny"])
    t_env = make_env(cfg, batch_size=5, seed=7)
    b_env = make_env(cfg, batch_size=5, seed=7, transforms=False)
    obs = ObservationHistory(int(cfg.history))
    td_t, td_b = t_env.reset(), b_env.reset()
    gen = torch.Generator().manual_seed(0)
    for step in range(25):  # tiny episodes last 20 steps: auto-resets happen in between
        out = obs(*(td_b[k] for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC,
                                       keys.STEP_COUNT)))
        if step == 3:  # a second call on the same observation changes nothing
            out = obs(*(td_b[k] for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC,
                                           keys.STEP_COUNT)))
        torch.testing.assert_close(out[0], td_t[keys.ROBOT_RC])
        for k, got in zip(FRAME_KEYS, out[2:]):
            torch.testing.assert_close(got, td_t[hist_key(k)], msg=f"step {step}, {k}")
        action = torch.rand(5, 2, generator=gen) * 2 - 1
        td_t["action"], td_b["action"] = action, action.clone()
        _, td_t = t_env.step_and_maybe_reset(td_t)
        _, td_b = b_env.step_and_maybe_reset(td_b)
    with pytest.raises(RuntimeError, match="skipped a step"):
        obs(*(td_b[k] for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC)),
            td_b[keys.STEP_COUNT] + 5)
    other = make_env(_compose(["env=tiny", "env.num_humans=1"]), batch_size=5, seed=1, transforms=False).reset()
    out = obs(*(other[k] for k in (keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC,
                                    keys.STEP_COUNT)))  # a new setting (fewer agents) starts a fresh window
    assert out[3].shape == (5, int(cfg.history), 2, 7)


def test_csv_writer_truncates_resumed_rows_and_widens_header(tmp_path) -> None:
    w = CSVWriter(tmp_path / "train.csv")
    for i in (1, 2, 3):
        w.write({"iteration": i, "loss": 0.5 * i})
    w.write({"iteration": 4, "loss": 2.0, "val_success_rate": 0.25})  # new column: header widened
    with (tmp_path / "train.csv").open("a") as f:
        f.write("5,2.")  # a killed run's half-written line
    w = CSVWriter(tmp_path / "train.csv")
    assert [r["iteration"] for r in w.rows()] == ["1", "2", "3", "4"]
    assert w.rows()[0]["val_success_rate"] == "" and w.rows()[3]["val_success_rate"] == "0.25"
    assert w.truncate(2) == 2
    w.write({"iteration": 3, "loss": 9.0})
    assert [(r["iteration"], r["loss"]) for r in CSVWriter(tmp_path / "train.csv").rows()] == [
        ("1", "0.5"), ("2", "1"), ("3", "9")]


def test_atomic_save_never_leaves_a_torn_file(tmp_path) -> None:
    path = tmp_path / "checkpoint.pt"
    atomic_save({"a": torch.ones(3)}, path)

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_save({"a": Unpicklable()}, path)
    assert torch.equal(torch.load(path)["a"], torch.ones(3))  # the old checkpoint survives
    with pytest.raises(ValueError, match="not a navidiff training checkpoint"):
        load_checkpoint(path)
    with pytest.raises(FileNotFoundError, match="nothing.pt"):
        load_checkpoint(tmp_path / "nothing.pt")


def _train(run_dir: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "recipes/train.py", "env=tiny", "model/encoder=mlp", "algo.num_envs=4",
           "algo.rollout_steps=10", "algo.total_frames=160", "train.checkpoint_every=1", "train.eval_every=2",
           "train.eval_episodes=4", "train.max_iterations=2", "train.progress=false", "eval.episodes=8",
           "eval.humans=[2,3]", "eval.bootstrap=10", "threads=1", f"run_dir={run_dir}", *extra]
    out = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
                         env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def _csv(run_dir: Path) -> list[dict[str, str]]:
    return CSVWriter(run_dir / "train.csv").rows()


def test_train_recipe_smoke_kill_and_resume(tmp_path) -> None:
    """The same command three times: stops at 2 of 4 iterations, resumes to the end, then has nothing to do."""
    run = tmp_path / "run"
    out = _train(run)
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert (ckpt["iteration"], ckpt["frames"]) == (2, 80) and "rerun the same command" in out.stdout
    assert [r["iteration"] for r in _csv(run)] == ["1", "2"] and not (run / "metrics.json").exists()
    # what a kill leaves behind: a half-written CSV row and a torn temporary checkpoint
    with (run / "train.csv").open("a") as f:
        f.write("3,120,0.")
    (run / "checkpoint.pt.tmp").write_bytes(b"torn")

    out = _train(run)
    rows = _csv(run)
    assert [(r["iteration"], r["frames"]) for r in rows] == [("1", "40"), ("2", "80"), ("3", "120"), ("4", "160")]
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert (ckpt["iteration"], ckpt["frames"]) == (4, 160)
    val = float(rows[1]["val_success_rate"])  # validated at iteration 2 on train.eval_episodes=4 episodes
    assert 0 <= val <= 1 and abs(4 * val - round(4 * val)) < 1e-9 and rows[2]["val_success_rate"] == ""
    assert sum(float(r["episodes"]) for r in rows) > 0 and any(r["success_rate"] != "" for r in rows)
    for col in ("fps", "episodes", "loss_objective", "loss_critic", "kl_approx", "clip_fraction", "grad_norm"):
        assert all(r[col] != "" for r in rows), col
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["episodes_per_setting"] == 8 and metrics["humans"] == [2, 3] and metrics["tested"] == "policy.pt"
    for h in ("2", "3"):
        rates = [metrics["settings"][h][f"{k}_rate"] for k in ("success", "collision", "timeout")]
        assert sum(rates) == pytest.approx(1.0)
    assert str(run / "metrics.json") in out.stdout and (run / "table.md").exists()
    assert (run / "config.yaml").exists() and (run / ".hydra").is_dir()

    policy = load_policy(run / "policy.pt")  # the evaluation harness's loader, on a bare env
    env = make_env(_compose(["env=tiny"]), batch_size=3, seed=1, transforms=False)
    td = policy(env.reset())
    assert td[keys.ACTION].shape == (3, 2) and env.action_spec.is_in(td[keys.ACTION])

    out = _train(run)  # finished: nothing is trained or logged again
    assert "nothing to do" in out.stdout and len(_csv(run)) == 4


def test_test_policy_is_the_last_or_the_best_validated(tmp_path) -> None:
    cfg = _compose([*SMALL, f"run_dir={tmp_path}", "train.test_policy=best"])
    assert final_policy_file(cfg) == "policy.pt"  # never validated: there is no policy_best.pt
    (tmp_path / "policy_best.pt").write_bytes(b"saved by validate_and_keep_best")
    assert final_policy_file(cfg) == "policy_best.pt"
    cfg.train.test_policy = "last"
    assert final_policy_file(cfg) == "policy.pt"
    cfg.train.test_policy = "newest"
    with pytest.raises(ValueError, match="train.test_policy='newest': allowed: last, best"):
        final_policy_file(cfg)


def test_warm_start_copies_weights_and_rejects_another_model(tmp_path) -> None:
    """train.init_from: the new run's actor and critic equal the source's; another encoder width is refused."""
    cfg = _compose(SMALL)
    env = make_train_env(cfg)
    torch.manual_seed(1)
    src_actor, src_critic = make_models(cfg, env)
    ckpt = {k: 0 for k in ("optimizer", "iteration", "frames", "torch_rng", "env_rng", "sampler_rng", "logger",
                           "best_success", "seconds", "wall_seconds", "config", "version")}
    atomic_save({**ckpt, "actor": src_actor.state_dict(), "critic": src_critic.state_dict()}, tmp_path / "c.pt")
    torch.manual_seed(2)
    actor, critic = make_models(cfg, env)
    assert not torch.equal(next(iter(actor.parameters())), next(iter(src_actor.parameters())))
    warm_start(tmp_path / "c.pt", {"actor": actor, "critic": critic})
    for new, old in ((actor, src_actor), (critic, src_critic)):
        a, b = new.state_dict(), old.state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    wide, _ = make_models(_compose([*SMALL, "model.encoder.d_model=48"]), env)
    with pytest.raises(ValueError, match="init_from=.*actor does not fit this model config"):
        warm_start(tmp_path / "c.pt", {"actor": wide})


def _constant(action: list[float]) -> TensorDictModule:
    """A stand-in 'actor' commanding the same robot-centric velocity everywhere."""
    a = torch.tensor(action)
    return TensorDictModule(lambda r: a.expand(r.shape[0], 2).clone(), in_keys=[keys.ROBOT_RC], out_keys=[keys.ACTION])


def test_robot_frame_actions_are_rotated_to_the_world() -> None:
    """(v_pref, 0) in the robot frame is 'straight to the goal' from any start angle, in training and deployed."""
    cfg = _compose(["env=tiny", "env.num_humans=0", "env.num_static=0", "algo.num_envs=6", "seed=5"])
    env = make_train_env(cfg)
    td = env.rollout(20, _constant([1.0, 0.0]), break_when_any_done=False, auto_reset=True)
    assert torch.equal(td[keys.ACTION], torch.tensor([1.0, 0.0]).expand(6, 20, 2))  # collected: the policy's own
    first = td["next", keys.DONE].squeeze(-1).float().argmax(-1)
    assert (td["next", keys.EVENT][torch.arange(6), first] == keys.EVENT_SUCCESS).all()  # 4 m in < 5 s
    policy = make_deploy_policy(_constant([1.0, 0.0]), int(cfg.history))
    bare = make_env(cfg, batch_size=6, seed=5, transforms=False)
    record = rollout_events(bare, policy)
    assert (record["event"] == keys.EVENT_SUCCESS).all()
    wrong = make_deploy_policy(_constant([1.0, 0.0]), int(cfg.history), action_frame="world")
    assert not (rollout_events(bare, wrong)["event"] == keys.EVENT_SUCCESS).all()  # world +x misses most goals


def test_bench_train_prints_one_json_line_per_configuration() -> None:
    cmd = [sys.executable, "recipes/bench_train.py", "--num-envs", "2", "4", "--iterations", "1", "--warmup", "0",
           "--override", "env=tiny", "env.num_humans=3", "model/encoder=mlp", "algo.rollout_steps=5"]
    out = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
                         env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [json.loads(line) for line in out.stdout.strip().splitlines()]
    assert [(r["num_envs"], r["frames_per_batch"]) for r in lines] == [(2, 10), (4, 20)], lines
    for r in lines:
        assert r["experiment"] == "navistar" and r["humans"] == 3 and r["encoder"] == "make_mlp_encoder"
        assert r["train_frames_per_s"] > 0 and r["collect_frames_per_s"] > 0 and r["peak_rss_mb"] > 0


def test_bench_train_runs_a_pipeline_stage_as_configured() -> None:
    """--stage pretrain benchmarks experiment=navidiff's PPO stage with its own loss values (pretrain.epochs),
    not algo/ppo's defaults; the batch layout stays the flags'."""
    import importlib.util

    from omegaconf import OmegaConf

    spec = importlib.util.spec_from_file_location("bench_train", REPO_ROOT / "recipes" / "bench_train.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    over = bench.stage_overrides(REPO_ROOT, "navidiff", "pretrain")
    pretrain = OmegaConf.to_container(OmegaConf.load(REPO_ROOT / "conf" / "experiment" / "navidiff.yaml").pretrain)
    ppo = OmegaConf.load(REPO_ROOT / "conf" / "algo" / "ppo.yaml")
    assert over[:2] == ["algo=ppo", "pretrain=null"]
    own = {f"algo.{k}={json.dumps(v)}" for k, v in pretrain.items() if k not in ("num_envs", "rollout_steps")
           and not isinstance(v, dict) and v != ppo[k]}
    own |= {f"algo.train_reward_weights.{k}={v}" for k, v in pretrain["train_reward_weights"].items()}  # mapping: per entry
    assert "algo.lr=0.001" in own and set(over[2:]) == own  # the stage's lr (algo/ppo: NaviSTAR's 4e-5), ...
    assert {'algo.train_reward="preference"', "algo.train_reward_weights.w_side=2.0"} <= own  # ... and its reward
    assert not any(o.startswith(("algo.num_envs=", "algo.rollout_steps=")) for o in over)
    assert bench.stage_overrides(REPO_ROOT, "navistar", "all") == []


def test_bench_train_passes_a_stages_reward_weights(tmp_path) -> None:
    """A stage with `train_reward_weights` set (a mapping field) is benchmarked with them: one override per set
    entry (it was skipped, so such a stage ran with the teachers' weights)."""
    import importlib.util
    import shutil

    spec = importlib.util.spec_from_file_location("bench_train", REPO_ROOT / "recipes" / "bench_train.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    shutil.copytree(REPO_ROOT / "conf", tmp_path / "conf")
    exp = tmp_path / "conf" / "experiment" / "navidiff.yaml"
    text = exp.read_text()
    assert "    w_speed: 0.0  #" in text and "    w_side: 2.0  #" in text
    exp.write_text(text.replace("    w_speed: 0.0  #", "    w_speed: null  #").replace("    w_side: 2.0  #", "    w_side: 3.5  #"))
    over = bench.stage_overrides(tmp_path, "navidiff", "pretrain")
    assert 'algo.train_reward="preference"' in over
    assert {"algo.train_reward_weights.w_dist=0.0", "algo.train_reward_weights.w_side=3.5"} <= set(over)
    assert not any(o.startswith("algo.train_reward_weights.w_speed") for o in over)  # null: the teachers'


def test_truncated_or_corrupt_files_name_the_file_and_say_what_to_do(tmp_path):
    """Every loader of a navidiff file (training checkpoint, policy.pt, Planner, exported program) turns
    a torn copy into one ValueError naming the path, not a bare UnpicklingError / zip error."""
    from navidiff.deploy import Planner
    from navidiff.deploy.export import load_exported
    from navidiff.eval.evaluate import load_policy

    good = tmp_path / "good.pt"
    torch.save({"policy": torch.nn.Linear(3, 3).state_dict(), "config": {"a": 1}}, good)
    data = good.read_bytes()
    torn, junk = tmp_path / "torn.pt", tmp_path / "junk.pt"
    torn.write_bytes(data[: len(data) // 2])
    junk.write_bytes(b"\x80\x04not a pickle at all")
    loaders = (load_checkpoint, load_policy, Planner.from_checkpoint, load_exported)
    for path in (torn, junk):
        for load in loaders:
            with pytest.raises(ValueError, match=re.escape(str(path)) + r".*\(\d+ bytes\) cannot be read: \w+.*"
                               "truncated, corrupt or not a torch file; copy it again"):
                load(path)


def _kill_when_checkpointed(cmd: list[str], ckpt: Path, iteration: int, timeout: float = 240.0) -> None:
    """Starts ``cmd``, SIGKILLs it as soon as ``ckpt`` holds at least ``iteration`` (mid-run, no clean stop)."""
    import signal
    import time

    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout:
            if proc.poll() is not None:
                raise AssertionError(f"finished before it could be killed: {proc.stderr.read()[-2000:]}")
            if ckpt.exists() and load_checkpoint(ckpt)["iteration"] >= iteration:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
                assert proc.returncode == -signal.SIGKILL
                return
            time.sleep(0.05)
        raise AssertionError(f"no checkpoint with iteration >= {iteration} within {timeout} s")
    finally:
        if proc.poll() is None:
            proc.kill()


def _restored_digest(stdout: str, ckpt: Path) -> str:
    """The digest the run printed after restoring ``ckpt`` (a pipeline resumes each stage's own checkpoint)."""
    found = re.findall(rf"resumed {re.escape(str(ckpt))} at iteration \d+ \(\d+ frames\); restored state digest "
                       r"([0-9a-f]{16})", stdout)
    assert len(found) == 1, stdout[-2000:]
    return found[0]


def test_sigkilled_ppo_run_resumes_exactly_the_checkpointed_state(tmp_path) -> None:
    """SIGKILL mid-run, then the same command: the live weights, optimizer, RNG states and counters after
    the restore hash to the checkpoint the kill left (deleting any restore line changes the digest)."""
    import shutil

    run = tmp_path / "run"
    args = ["env=tiny", "model/encoder=mlp", "algo.num_envs=4", "algo.rollout_steps=10", "algo.total_frames=20000",
            "train.checkpoint_every=1", "train.eval_every=0", "train.progress=false", "train.final_eval=false",
            "threads=1", f"run_dir={run}"]
    _kill_when_checkpointed([sys.executable, "recipes/train.py", *args], run / "checkpoint.pt", 3)
    shutil.copy(run / "checkpoint.pt", tmp_path / "killed.pt")
    ck = load_checkpoint(tmp_path / "killed.pt")
    expected = checkpoint_digest(ck)
    assert ck["optimizer"]["state"]  # Adam moments exist: the optimizer state is part of what is checked
    out = subprocess.run([sys.executable, "recipes/train.py", *args, "train.max_iterations=1"], cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=300, env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert _restored_digest(out.stdout, run / "checkpoint.pt") == expected
    rows = _csv(run)
    assert [int(r["iteration"]) for r in rows] == list(range(1, ck["iteration"] + 2))  # the rows after it were dropped
    assert load_checkpoint(run / "checkpoint.pt")["iteration"] == ck["iteration"] + 1


def test_resume_refuses_another_config_and_names_fields_added_since(tmp_path) -> None:
    from navidiff.train.checkpoint import CHECKPOINT_KEYS
    from navidiff.train.loop import load_resumable

    old = {"env": {"time_step": 0.25, "orca": {"safety_space": 0.25}}, "model": {"actor": {"hidden": 64}},
           "algo": {"lr": 1e-3}, "seed": 0, "history": 6, "dtype": "float32", "action_frame": "robot"}
    path = tmp_path / "checkpoint.pt"
    atomic_save({**{k: 0 for k in CHECKPOINT_KEYS}, "config": old}, path)
    same = json.loads(json.dumps(old))
    assert load_resumable(path, same)["config"] == old
    other = json.loads(json.dumps(old))
    other["env"]["time_step"], other["model"]["actor"]["hidden"] = 0.1, 128
    with pytest.raises(ValueError, match=r"holds a checkpoint of a different config \(env.time_step, "
                                         r"model.actor.hidden differ\)"):
        load_resumable(path, other)
    newer = json.loads(json.dumps(old))
    newer["env"]["orca"]["backend"], newer["model"]["actor"]["init_reads_cond"] = "auto", False
    with pytest.warns(UserWarning, match=r"config fields added since this checkpoint was written resume at their "
                                         r"current values: env.orca.backend='auto', model.actor.init_reads_cond=False"):
        load_resumable(path, newer)
