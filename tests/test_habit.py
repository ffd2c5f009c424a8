"""navidiff.train.habit: a side-mirrored PPO stage's passing habit read before fine-tuning, and the canonical side
swapped when the habit is on the wrong side (``side_habit_episodes``)."""
from __future__ import annotations

import json
import shutil

import pytest
import torch
from hydra import compose, initialize_config_dir

from navidiff.eval.evaluate import load_policy
from navidiff.models.mirror import find_mirror
from navidiff.train import habit
from navidiff.train.habit import HABIT_FILE, apply_side_habit, measure_side_habit

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

FIXTURE = REPO_ROOT / "tests" / "data" / "policies" / "navidiff_2026-12-22.pt"  # a mirrored actor's policy.pt
SIZES = ["experiment=navidiff", "env=tiny", "env.num_humans=3", "model.encoder.d_model=16", "model.encoder.ffn=32",
         "model.actor.hidden=32", "model.actor.candidates=4", "model.ph.hidden=16", "run_dir=/nonexistent"]


def _cfg(*extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*SIZES, *extra])


def _pretrain(tmp_path):
    d = tmp_path / "pretrain"
    d.mkdir()
    shutil.copy(FIXTURE, d / "policy.pt")
    return d


def test_measured_share_is_the_requested_side_passes_over_all(tmp_path) -> None:
    cfg = _cfg()
    policy = load_policy(FIXTURE)
    got = measure_side_habit(policy, cfg, 40)
    assert got["passes"] > 0 and 0 <= got["on_side"] <= got["passes"]
    assert got["side_compliance"] == got["on_side"] / got["passes"]
    find_mirror(policy).canonical_side = -1.0  # the swapped networks meet the same scenes: another count
    assert measure_side_habit(policy, cfg, 40) != got


@pytest.mark.parametrize("share, side", [(0.3, -1), (0.7, 1), (float("nan"), 1)])
def test_a_wrong_side_habit_swaps_the_canonical_side_once(tmp_path, monkeypatch, share, side) -> None:
    d = _pretrain(tmp_path)
    monkeypatch.setattr(habit, "measure_side_habit",
                        lambda policy, cfg, n: {"passes": 10, "on_side": 3, "side_compliance": share})
    cfg = apply_side_habit(_cfg("side_habit_episodes=50"), d)
    assert cfg.model.actor.canonical_side == side
    record = json.loads((d / HABIT_FILE).read_text())
    assert record["canonical_side"] == side and record["episodes"] == 50 and record["canonical_side_before"] == 1
    assert (d / "policy_habit.pt").exists() is (side == -1)
    if side == -1:  # the PPO stage's policy as the fine-tuning stage starts it: same weights, side swapped
        swapped, original = load_policy(d / "policy_habit.pt"), load_policy(d / "policy.pt")
        assert find_mirror(swapped).side() == -1.0 and find_mirror(original).side() == 1.0
        for (k, a), b in zip(swapped.state_dict().items(), original.state_dict().values()):
            assert torch.equal(a, b), k
    # a resumed pipeline reads the record, it does not measure again
    monkeypatch.setattr(habit, "measure_side_habit", lambda *a: pytest.fail("measured twice"))
    assert apply_side_habit(_cfg("side_habit_episodes=50"), d).model.actor.canonical_side == side


def test_no_habit_step_without_episodes_or_mirror_and_a_bad_value_is_refused(tmp_path, monkeypatch) -> None:
    d = _pretrain(tmp_path)
    monkeypatch.setattr(habit, "measure_side_habit", lambda *a: pytest.fail("measured"))
    assert apply_side_habit(_cfg("side_habit_episodes=0"), d).model.actor.canonical_side == 1
    assert apply_side_habit(_cfg("side_habit_episodes=50", "model.actor.side_mirror=false"), d
                            ).model.actor.canonical_side == 1
    assert not (d / HABIT_FILE).exists()
    from navidiff.train.pipeline import run_training

    with pytest.raises(ValueError, match=r"side_habit_episodes=-3: must be an integer >= 0"):
        run_training(_cfg("side_habit_episodes=-3", "eval.humans=[3]", f"run_dir={tmp_path / 'run'}"))
    assert not (tmp_path / "run").exists()


def test_the_habit_is_read_without_the_deploy_time_selection() -> None:
    """A policy.pt saved with `select` on passes on the requested side by construction: the habit step reads the
    networks alone (the same actor, the selection taken out), and what it reads differs from the selected policy's."""
    from navidiff.deploy.policy import rebuild
    from navidiff.deploy.select import check_select

    cfg = _cfg()
    plain = load_policy(FIXTURE)
    selected = rebuild(plain, select=check_select({"mode": "preference"}))
    bare = habit.habit_policy(selected)
    assert not bare.select.on and bare.module[1] is selected.module[1]
    assert measure_side_habit(bare, cfg, 40) == measure_side_habit(plain, cfg, 40)
    assert measure_side_habit(selected, cfg, 40) != measure_side_habit(plain, cfg, 40)
