"""PPO pre-training -> RLHF + SAC on env=tiny: stages, label store, relabelling, kill-and-resume."""
from __future__ import annotations

import json
import sqlite3

import pytest
import torch
from hydra import compose, initialize_config_dir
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

TINY = ["experiment=navidiff", "env=tiny", "env.num_humans=3", "model.encoder.d_model=16", "model.actor.hidden=64",
        "algo.num_envs=4", "algo.frames_per_batch=40", "algo.total_frames=800", "algo.batch_size=32",
        "algo.updates_per_batch=2", "algo.q_warmup_updates=4", "algo.q_hidden=[32]", "pretrain.num_envs=4",
        "pretrain.rollout_steps=10", "pretrain.total_frames=80", "algo.seed_frames=200", "algo.num_interact=200",
        "algo.queries_per_round=20", "algo.max_feedback=60", "algo.segment_length=8", "algo.reward_epochs=5",
        "eval.episodes=4", "eval.humans=[2,3]", "eval.bootstrap=10", "train.progress=false", "train.eval_every=10",
        "train.eval_episodes=4", "train.checkpoint_every=5", "logger=csv"]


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
    rows = CSVWriter(run / "train.csv").rows()
    assert [int(r["iteration"]) for r in rows] == list(range(1, 21))
    labelled = [(int(r["iteration"]), int(float(r["rlhf_labels"]))) for r in rows if r.get("rlhf_labels")]
    assert [n for _, n in labelled] == [20, 40, 60]  # three rounds, then max_feedback stops them
    assert all(0.0 <= float(r["rlhf_oracle_agreement"]) <= 1.0 for r in rows if r.get("rlhf_oracle_agreement"))
    with sqlite3.connect(run / "labels.sqlite") as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        n_labels = db.execute("SELECT COUNT(*) FROM labels").fetchone()[0]
        n_queries = db.execute("SELECT COUNT(*) FROM queries").fetchone()[0]
        teachers = {t for (t,) in db.execute("SELECT DISTINCT teacher FROM labels")}
    assert n_labels == n_queries == 60 and teachers == {"oracle"}
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["humans"] == [2, 3] and (run / "policy.pt").exists()


def test_feedback_round_relabels_the_whole_buffer_and_nothing_else(tmp_path) -> None:
    cfg = _cfg(f"run_dir={tmp_path}", f"algo.label_store={tmp_path / 'labels.sqlite'}", "algo.seed_frames=120")
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, _ = make_models(cfg, env)
    feedback = PreferenceFeedback(cfg)
    buffer = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=16)
    collector = make_collector(env, actor, cfg.algo, 160)  # 4 batches of 40 frames (rollout_steps 10)
    for batch in collector:
        buffer.extend(feedback.on_batch(batch).reshape(-1))
    collector.shutdown()
    before = buffer[:].clone()
    stats = feedback.maybe_update(160, buffer)
    assert stats["rlhf_labels"] == 20 and feedback.trained
    after = buffer[:]
    predicted = feedback.model.predict(features_from_td(after, 5, False, action_frame="executed"))
    torch.testing.assert_close(after["next", keys.REWARD].squeeze(-1), predicted)
    assert not torch.equal(after["next", keys.REWARD], before["next", keys.REWARD])
    for key in before.keys(True, True):
        if key != ("next", keys.REWARD):
            assert torch.equal(after.get(key), before.get(key)), key
    feedback.store.close()
