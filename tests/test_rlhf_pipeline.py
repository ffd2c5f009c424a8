"""PPO pre-training -> RLHF + SAC on env=tiny: stages, label store, relabelling, kill-and-resume."""
from __future__ import annotations

import json
import sqlite3

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.data import LazyTensorStorage, ReplayBuffer

from navidiff import keys
from navidiff.rlhf.reward_model import features_from_td
from navidiff.train.checkpoint import load_checkpoint
from navidiff.train.logging import CSVWriter
from navidiff.train.loop import make_models, make_train_env
from navidiff.train.on_policy import make_collector
from navidiff.train.pipeline import run_training
from navidiff.train.rlhf import PreferenceFeedback

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

TINY = ["experiment=navidiff", "algo=rlhf", "env=tiny", "env.num_humans=3", "model.encoder.d_model=16", "model.actor.hidden=64",
        "algo.num_envs=4", "algo.frames_per_batch=40", "algo.total_frames=800", "algo.batch_size=32",
        "algo.updates_per_batch=2", "algo.q_warmup_updates=4", "algo.q_hidden=[32]", "pretrain.num_envs=4",
        "pretrain.rollout_steps=10", "pretrain.total_frames=80", "algo.seed_frames=200", "algo.num_interact=200",
        "algo.queries_per_round=20", "algo.max_feedback=60", "algo.segment_length=8", "algo.reward_epochs=5",
        "eval.episodes=4", "eval.humans=[2,3]", "eval.bootstrap=10", "train.progress=false", "train.eval_every=10",
        "train.eval_episodes=4", "algo.val_episodes=4", "train.checkpoint_every=5", "logger=csv"]


def _cfg(*extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*TINY, *extra])


def test_pipeline_pretrains_then_fine_tunes_on_labels_and_resumes(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("WANDB_MODE", "disabled")
    run = tmp_path / "run"
    first = run_training(_cfg(f"run_dir={run}", "train.max_iterations=8"))  # killed after 8 SAC iterations
    assert not first["finished"] and first["iteration"] == 8
    assert (run / "pretrain" / "metrics.json").exists()  # the "before" row: PPO stage evaluated
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt["iteration"] == 8 and len(ckpt["buffer"]) == 8 * 40 and ckpt["feedback"]["rounds"] == 1
    result = run_training(_cfg(f"run_dir={run}", "train.max_iterations=null"))  # the same command, resumed
    assert result["finished"] and result["frames"] == 800 and result["resumed_from"] == 8
    habit = json.loads((run / "pretrain" / "side_habit.json").read_text())  # read once, before the first RLHF step
    share = habit["side_compliance"]
    assert habit["canonical_side"] == (-1 if share is not None and share < 0.5 else 1)
    assert OmegaConf.load(run / "config.yaml").model.actor.canonical_side == habit["canonical_side"]
    rows = CSVWriter(run / "train.csv").rows()
    assert [int(r["iteration"]) for r in rows] == list(range(1, 21))
    labelled = [(int(r["iteration"]), int(float(r["rlhf_labels"]))) for r in rows if r.get("rlhf_labels")]
    assert [n for _, n in labelled] == [20, 40, 60]  # three rounds, then max_feedback stops them
    agreement = [float(r["rlhf_oracle_agreement"]) for r in rows if r.get("rlhf_oracle_agreement")]
    env_only = [float(r["rlhf_env_agreement"]) for r in rows if r.get("rlhf_env_agreement")]
    print("tiny pipeline oracle agreement per round:", agreement, "env reward alone:", env_only)
    assert len(agreement) == len(env_only) == 3 and agreement[-1] >= 0.87  # got 0.889 (the env reward alone: 0.864) with experiment=navidiff's side-mirrored actor; 0.925 / 0.93 before it
    weights = [[float(r[f"rlhf_weight_{n}"]) for n in ("dist", "speed", "side")] for r in rows if r.get("rlhf_labels")]
    print("tiny pipeline learned weights per round (dist, speed, side):", weights)
    assert len(weights) == 3 and weights[-1][0] < -0.1 and weights[-1][2] < -0.1  # got -0.150 / -0.135: the oracle charges a gap shortfall and a wrong-side pass (5 epochs per round from 0, so small)
    teacher_right = [float(r["rlhf_teacher_accuracy"]) for r in rows if r.get("rlhf_teacher_accuracy")]
    assert teacher_right == [1.0, 1.0, 1.0]  # the oracle's stored labels all pick the oracle's segment
    with sqlite3.connect(run / "labels.sqlite") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        n_labels = db.execute("SELECT COUNT(*) FROM labels").fetchone()[0]
        n_queries = db.execute("SELECT COUNT(*) FROM queries").fetchone()[0]
        teachers = {t for (t,) in db.execute("SELECT DISTINCT teacher FROM labels")}
    assert n_labels == n_queries == 60 and teachers == {"oracle"}
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["humans"] == [2, 3] and (run / "policy.pt").exists()


def _feedback_and_buffer(tmp_path, frames: int, *extra: str):
    """A PreferenceFeedback on the tiny env and a buffer filled through its `on_batch` (40-frame batches)."""
    cfg = _cfg(f"run_dir={tmp_path}", f"algo.label_store={tmp_path / 'labels.sqlite'}", *extra)
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    feedback = PreferenceFeedback(cfg)
    buffer = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=16)
    collector = make_collector(env, actor, cfg.algo, frames)
    for batch in collector:
        buffer.extend(feedback.on_batch(batch).reshape(-1))
    collector.shutdown()
    return feedback, buffer


PAPER_REWARD = ("algo.learned_reward=all", "algo.reward_inputs=raw", "algo.reward_net=mlp")  # B-Pref's MLP replacing it


def _expected_reward(feedback: PreferenceFeedback, td) -> torch.Tensor:
    """What the buffer should hold after relabelling: the model's reward (+ the kept env reward when residual)."""
    predicted = feedback.model.predict(feedback.model.features(td, action_frame="executed"))
    return predicted + td["next", keys.ENV_REWARD].squeeze(-1) if feedback.residual else predicted


@pytest.mark.parametrize("reward", ["residual", "all"])
def test_feedback_round_relabels_the_whole_buffer_and_nothing_else(tmp_path, reward) -> None:
    """experiment=navidiff's residual reward (env reward + 3 weights on the compliance inputs) and the paper's
    reading (B-Pref's MLP on the raw inputs replacing the env reward)."""
    extra = PAPER_REWARD if reward == "all" else ()
    feedback, buffer = _feedback_and_buffer(tmp_path, 160, "algo.seed_frames=120", *extra)  # 4 batches of 40 frames
    assert feedback.residual == (reward == "residual")
    before = buffer[:].clone()
    torch.testing.assert_close(before["next", keys.ENV_REWARD], before["next", keys.REWARD])  # kept beside it
    stats = feedback.maybe_update(160, buffer)
    assert stats["rlhf_labels"] == 20 and feedback.trained
    for name in ("rlhf_success_share", "rlhf_collision_share"):  # of the 40 compared segments
        assert 0.0 <= stats[name] <= 1.0 and abs(40 * stats[name] - round(40 * stats[name])) < 1e-5
    after = buffer[:]
    torch.testing.assert_close(after["next", keys.REWARD].squeeze(-1), _expected_reward(feedback, after))
    assert not torch.equal(after["next", keys.REWARD], before["next", keys.REWARD])
    for key in before.keys(True, True):
        if key != ("next", keys.REWARD):
            assert torch.equal(after.get(key), before.get(key)), key
    feedback.store.close()


def test_social_learned_reward_keeps_the_env_outcome_on_terminal_steps(tmp_path) -> None:
    """algo.learned_reward=social: after a fitted round every success / collision step of the buffer holds
    the env's +10 / -20 (env.reward), every other step the model's reward; new batches likewise."""
    feedback, buffer = _feedback_and_buffer(tmp_path, 160, "algo.seed_frames=120", *PAPER_REWARD,
                                            "algo.learned_reward=social")
    assert feedback.maybe_update(160, buffer)["rlhf_fitted"] == 1.0
    after = buffer[:]
    event = after["next", keys.EVENT]
    reward = after["next", keys.REWARD].squeeze(-1)
    predicted = _expected_reward(feedback, after)
    success, collision = event == keys.EVENT_SUCCESS, event == keys.EVENT_COLLISION
    assert collision.any()  # the tiny env's random-ish policy collides
    assert (reward[success] == 10.0).all() and (reward[collision] == -20.0).all()
    other = ~(success | collision)
    torch.testing.assert_close(reward[other], predicted[other])
    assert predicted.abs().max() < 1.0  # the model's own range could not carry the outcomes
    with pytest.raises(ValueError, match=r"algo.learned_reward='terminal': allowed: all, social, residual"):
        PreferenceFeedback(_cfg(f"run_dir={tmp_path}", "algo.learned_reward=terminal"))
    feedback.store.close()


def test_pipeline_with_every_network_reading_the_preference(tmp_path, monkeypatch) -> None:
    """model.actor.init_reads_cond, model.critic.reads_preference and algo.q_reads_preference through
    both stages: the checkpoints hold networks whose first layers take the preference's 3 inputs."""
    monkeypatch.setenv("WANDB_MODE", "disabled")
    run = tmp_path / "run"
    result = run_training(_cfg(f"run_dir={run}", "model.actor.init_reads_cond=true", "model.critic.reads_preference=true",
                               "algo.q_reads_preference=true", "algo.total_frames=240", "eval.humans=[3]"))
    assert result["finished"] and result["frames"] == 240
    pre, fine = load_checkpoint(run / "pretrain" / "checkpoint.pt"), load_checkpoint(run / "checkpoint.pt")
    d, cond = 16, 3 + 2 * 16  # encoder width, I_C width (preference + mean / max of the obstacle features)
    v_first = next(w for k, w in pre["critic"].items() if k.endswith("weight") and "encoder" not in k)
    assert v_first.shape[1] == d + 3  # [robot_feat, preference]
    q_first = next(w for k, w in fine["critic"].items() if k.endswith("mlp.0.weight"))
    assert q_first.shape[1] == d + 2 + 3  # [robot_feat, action, preference]
    f_mu = next(w for k, w in fine["actor"].items() if k.endswith("f_mu.0.weight"))
    assert f_mu.shape[1] == 2 + d + cond  # [anchor, robot_feat, I_C]


@pytest.mark.parametrize("answers", [0, 1, 12])
def test_human_teacher_rounds_relabel_only_with_a_fitted_model(tmp_path, monkeypatch, answers) -> None:
    """teacher=human: a person (simulated during human_wait_s) answers 0, 1 or 12 of the round's 20
    queries. With fewer than 2 labels no model is fitted: the buffer keeps the env reward and the round
    warns; with 12 the model is fitted and the buffer holds its rewards."""
    import navidiff.train.rlhf as rlhf_mod

    feedback, buffer = _feedback_and_buffer(tmp_path, 160, "algo.seed_frames=120", "algo.teacher=human",
                                            "algo.human_wait_s=1")
    before = buffer[:].clone()

    class Person:  # answers `answers` open queries while the trainer waits
        @staticmethod
        def sleep(_seconds: float) -> None:
            for _ in range(answers):
                q = feedback.store.next_query()
                feedback.store.add_label(q["left"], q["right"], 1.0, teacher="human", query_id=q["id"])

        perf_counter = staticmethod(rlhf_mod.time.perf_counter)

    monkeypatch.setattr(rlhf_mod, "time", Person)
    if answers < 2:
        with pytest.warns(RuntimeWarning, match="no reward model fitted; the replay buffer and new batches keep the env"):
            stats = feedback.maybe_update(160, buffer)
        assert not feedback.trained and stats["rlhf_fitted"] == 0.0
        assert torch.equal(buffer[:]["next", keys.REWARD], before["next", keys.REWARD])  # env reward kept
        if answers == 0:
            assert "rlhf_new_labels" in stats and stats["rlhf_new_labels"] == 0
    else:
        stats = feedback.maybe_update(160, buffer)
        assert feedback.trained and stats["rlhf_fitted"] == 1.0 and stats["rlhf_new_labels"] == answers
        torch.testing.assert_close(buffer[:]["next", keys.REWARD].squeeze(-1), _expected_reward(feedback, buffer[:]))
    feedback.store.close()


def test_human_teacher_round_without_answers_says_so(tmp_path, monkeypatch) -> None:
    import navidiff.train.rlhf as rlhf_mod

    feedback, buffer = _feedback_and_buffer(tmp_path, 80, "algo.seed_frames=40", "algo.teacher=human",
                                            "algo.human_wait_s=1")
    monkeypatch.setattr(rlhf_mod.time, "sleep", lambda s: None)
    with pytest.warns(RuntimeWarning, match=r"no labels arrived within algo.human_wait_s=1 s \(teacher=human\)"):
        feedback.maybe_update(80, buffer)
    feedback.store.close()


def test_sigkilled_rlhf_stage_resumes_weights_optimizers_buffer_and_feedback(tmp_path) -> None:
    """The RLHF + SAC stage SIGKILLed mid-run: the same command restores exactly the checkpointed actor,
    Q-networks, loss (alpha), optimizers, RNG, replay buffer and feedback state (their digest)."""
    import shutil
    import subprocess
    import sys

    from navidiff.train.checkpoint import checkpoint_digest
    from test_train import _kill_when_checkpointed, _restored_digest

    run = tmp_path / "run"
    args = [*TINY, "algo.total_frames=40000", "train.checkpoint_every=1", "train.final_eval=false", "train.eval_every=0",
            "threads=1", f"run_dir={run}"]
    cmd = [sys.executable, "recipes/train.py", *args]
    _kill_when_checkpointed(cmd, run / "checkpoint.pt", 6)  # past the first feedback round (seed_frames 200)
    shutil.copy(run / "checkpoint.pt", tmp_path / "killed.pt")
    ck = load_checkpoint(tmp_path / "killed.pt")
    assert ck["feedback"]["trained"] and len(ck["buffer"]) == ck["frames"]
    # the file holds the frames collected, not the buffer's preallocated capacity (algo.buffer_size 200k rows)
    held = sum(v.numel() * v.element_size() for v in ck["buffer"].values(True, True))
    assert (tmp_path / "killed.pt").stat().st_size < held + 20_000_000  # 7.9 MB here; the capacity: 525 MB
    expected = checkpoint_digest(ck)
    out = subprocess.run([*cmd, "train.max_iterations=1"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
                         env={"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert _restored_digest(out.stdout, run / "checkpoint.pt") == expected
    assert load_checkpoint(run / "checkpoint.pt")["iteration"] == ck["iteration"] + 1


def test_segment_tail_pad_is_checked_at_start_up() -> None:
    from navidiff.train.rlhf import check_rlhf

    check_rlhf(_cfg("algo.segment_tail_pad=7").algo)  # H - 1 with segment_length 8
    with pytest.raises(ValueError, match=r"algo.segment_tail_pad=8: must be an integer in \[0, segment_length - 1 = 7\]"):
        check_rlhf(_cfg("algo.segment_tail_pad=8").algo)


def _val(success: float, ret: float) -> dict:
    return {"success_rate": success, "collision_rate": 1.0 - success, "timeout_rate": 0.0, "discounted_return": ret,
            "navigation_time": 10.0, "social_score": 50.0, "episodes": 4,
            "terms": {"env": ret, "dist": 0.0, "speed": 0.0, "speed_rel": 0.0, "side": 0.0}}


def test_best_policy_rules_by_hand() -> None:
    from navidiff.train.loop import BEST_STATE, is_new_best

    state = {"iteration": 0, **BEST_STATE}
    seq = [(0, 0.90, 1.0, True), (10, 0.95, 0.5, False), (20, 0.885, 3.0, False), (30, 0.89, 2.0, True),
           (40, 0.99, 2.0, False), (50, 0.90, 2.5, True)]  # floor 0.89; ties in return keep the earlier
    for it, s, r, want in seq:
        state["iteration"] = it
        assert is_new_best(_val(s, r), state, "return", 0.01) is want, it
    assert state["best_iteration"] == 50 and state["best_return"] == 2.5 and abs(state["success_floor"] - 0.89) < 1e-12
    state = {"iteration": 0, **BEST_STATE}
    for it, s, want in [(10, 0.5, True), (20, 0.5, False), (30, 0.7, True), (40, 0.6, False)]:
        state["iteration"] = it
        assert is_new_best(_val(s, -5.0), state, "success", 0.01) is want, it
    assert state["best_iteration"] == 30 and state["best_success"] == 0.7
    assert not is_new_best({"success_rate": None}, state, "success", 0.0)  # no finished episode: no candidate


@pytest.mark.parametrize("field,value,message", [
    ("algo.best_by", "reward", r"algo.best_by='reward': allowed: success, return, trained"),
    ("algo.val_episodes", 0, r"algo.val_episodes=0: must be null \(train.eval_episodes\) or an integer >= 1"),
    ("algo.best_success_tolerance", 2, r"algo.best_success_tolerance=2: must be a success-rate difference in \[0, 1\]"),
    ("algo.test_policy", "newest", r"algo.test_policy='newest': allowed: null \(train.test_policy\), last, best"),
])
def test_best_policy_fields_are_checked_at_start_up(field, value, message) -> None:
    from navidiff.train.off_policy import check_sac

    with pytest.raises(ValueError, match=message):
        check_sac(_cfg(f"{field}={value}").algo, pretrained=True)  # the tiny config has a pretrain stage


@pytest.mark.parametrize("later,best", [(0.5, 0), (0.9, 10)])
def test_pretrained_policy_is_the_first_best_candidate(tmp_path, monkeypatch, later, best) -> None:
    """Validation is faked: the pre-trained policy validates at success 0.9 / return 1; every fine-tuned
    candidate at ``later`` / return 5. Below the floor (0.89) the pre-trained policy stays policy_best.pt and is
    what the final evaluation tests; at 0.9 the first fine-tuned candidate (iteration 10) replaces it."""
    import navidiff.train.loop as loop

    monkeypatch.setenv("WANDB_MODE", "disabled")
    calls = []

    def fake_validate(policy, cfg, episodes, humans=None):
        calls.append(episodes)
        return _val(0.9, 1.0) if len(calls) <= 2 else _val(later, 5.0)  # the PPO stage's, the pre-trained

    monkeypatch.setattr(loop, "validate", fake_validate)
    run = tmp_path / "run"
    result = run_training(_cfg(f"run_dir={run}", "algo.val_episodes=7", "algo.best_by=return"))
    assert result["finished"] and result["best_iteration"] == best
    # the PPO stage once on train.eval_episodes, then the pre-trained policy and iterations 10 and 20 on val_episodes
    assert calls == [4, 7, 7, 7]
    saved = torch.load(run / "policy_best.pt", weights_only=False)
    assert saved["iteration"] == best
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["tested"] == f"policy_best.pt (iteration {best})"
    if best == 0:  # the weights are the PPO stage's, untouched by SAC
        pre = load_checkpoint(run / "pretrain" / "checkpoint.pt")["actor"]
        mine = saved["policy"].state_dict()
        for k, v in pre.items():
            match = [m for m in mine if m.endswith(k)]
            assert match and torch.equal(mine[match[0]], v), k
        last = load_checkpoint(run / "checkpoint.pt")["actor"]
        assert any(not torch.equal(last[k], pre[k]) for k in pre)  # while SAC did move the actor


def test_labels_teach_what_the_env_reward_does_not(tmp_path) -> None:
    """Three feedback rounds of 100 oracle labels on the tiny env (experiment=navidiff's residual reward, its
    reward-fit budget), with a teacher who minds speed and distance 5x more than navidiff-pref-v1 (so that the
    env reward alone often ranks pairs against the teacher): the learned reward must agree with the oracle on
    fresh pairs above what the env reward alone does."""
    feedback, buffer = _feedback_and_buffer(
        tmp_path, 600, "algo.seed_frames=200", "algo.num_interact=200", "algo.queries_per_round=100",
        "algo.max_feedback=300", "algo.reward_epochs=200", "preference_reward.w_speed=5.0", "preference_reward.w_dist=50.0")
    rounds = [feedback.maybe_update(f, buffer) for f in (200, 400, 600)]
    assert [r["rlhf_labels"] for r in rounds] == [100, 200, 300]
    torch.manual_seed(0)
    learned, env_only = feedback.agreements(pairs=500)
    print(f"residual: oracle agreement {learned:.3f}, env reward alone {env_only:.3f}")
    assert learned >= 0.87 and learned >= env_only + 0.04  # got 0.893 and 0.827
    feedback.store.close()


@pytest.mark.parametrize("control", ["env", "oracle"])
def test_feedback_free_controls_train_on_the_env_or_the_true_reward(tmp_path, control) -> None:
    """algo.learned_reward=env / oracle (issue 15's controls of the same SAC stage): no query is asked, no
    model fitted; every stored step holds the env reward, or the teachers' true social reward of the step
    (navidiff-pref-v1 on the pre-action state and the executed velocity)."""
    from navidiff.rlhf.teachers import SocialRewardConfig, social_reward

    feedback, buffer = _feedback_and_buffer(tmp_path, 160, "algo.seed_frames=40", f"algo.learned_reward={control}")
    assert feedback.maybe_update(160, buffer) == {} and not feedback.trained
    assert feedback.store.counts()["queries"] == 0
    stored = buffer[:]
    env_r = stored["next", keys.ENV_REWARD].squeeze(-1)
    if control == "env":
        assert torch.equal(stored["next", keys.REWARD].squeeze(-1), env_r)
    else:
        steps = stored.select(keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC, keys.PREFERENCE)
        steps.set(keys.ACTION, stored["next", keys.ROBOT_STATE][..., 2:4]).set(keys.REWARD, env_r)
        true = social_reward(steps.unsqueeze(-1), SocialRewardConfig(**feedback.social.__dict__)).squeeze(-1)
        torch.testing.assert_close(stored["next", keys.REWARD].squeeze(-1), true)
        assert (true <= env_r + 1e-6).all() and (true < env_r - 1e-3).any()  # the preference terms only cost
    feedback.store.close()


def test_query_study_recipe_on_the_tiny_pipeline(tmp_path, monkeypatch, capsys) -> None:
    """recipes/query_study.py (run in-process) on a tiny PPO stage: one rollout collected and cached, each
    variant replayed through the RLHF schedule (3 rounds of 20 labels); the oracle's own labels are all right,
    the mistaken teacher's not, a bad --variant is refused naming it, a second run reuses the cached rollout."""
    import importlib.util
    import sys

    from navidiff.train.on_policy import run_ppo
    from navidiff.train.pipeline import pretrain_config

    monkeypatch.setenv("WANDB_MODE", "disabled")
    spec = importlib.util.spec_from_file_location("query_study", REPO_ROOT / "recipes" / "query_study.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    run = tmp_path / "run"
    run_ppo(pretrain_config(_cfg(f"run_dir={run}", "train.final_eval=false")))
    out = tmp_path / "study"
    args = ["query_study.py", "--checkpoint", str(run / "pretrain" / "checkpoint.pt"), "--pairs", "100",
            "--collect", " ".join([*TINY[1:], "algo.total_frames=600", "threads=1"]), "--out", str(out)]

    def main(*extra: str) -> list[dict]:
        monkeypatch.setattr(sys, "argv", [*args, *extra])
        recipe.main()
        return [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]

    lines = main("--variant", "navidiff=", "--variant", "mistake=algo.teacher=mistake")
    assert lines[0]["collected_frames"] == 600 and (out / "rollout.pt").exists()
    rows = {r["variant"]: r for r in lines[1:]}
    assert set(rows) == {"navidiff", "mistake"}
    for r in rows.values():
        assert r["labels"] == 60 and r["rounds"] == 3
        assert 0.0 <= r["oracle_agreement"] <= 1.0 and 0.0 <= r["env_agreement"] <= 1.0
    assert rows["navidiff"]["teacher_accuracy"] == 1.0 and rows["mistake"]["teacher_accuracy"] < 1.0
    table = (out / "query_study.md").read_text()
    assert "| navidiff |" in table and "| mistake | `algo.teacher=mistake` |" in table
    stamp = (out / "rollout.pt").stat().st_mtime_ns
    assert main("--variant", "navidiff=")[1]["labels"] == 60
    assert (out / "rollout.pt").stat().st_mtime_ns == stamp  # the cached rollout, not a new collection
    with pytest.raises(SystemExit, match="--variant='noname': expected name=override"):
        main("--variant", "noname")
