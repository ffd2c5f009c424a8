"""algo.train_reward=preference: a PPO stage trained on the teachers' true social reward (no labels)."""
from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir

from navidiff import keys
from navidiff.rlhf.teachers import social_reward
from navidiff.train.pipeline import run_training
from navidiff.train.true_reward import social_config, true_return

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

TINY_PPO = ["experiment=navidiff", "algo=ppo", "pretrain=null", "env=tiny", "env.num_humans=3",
            "model.encoder.d_model=16", "model.actor.hidden=64", "algo.num_envs=4", "algo.rollout_steps=10",
            "algo.total_frames=120", "eval.episodes=4", "eval.humans=[3]", "eval.bootstrap=10",
            "train.progress=false", "train.eval_every=3", "train.eval_episodes=4", "train.final_eval=false",
            "logger=csv", "env.preference.social_distance_range=[0.5,1.5]", "env.preference.sides=[-1,1]"]


def _cfg(*extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=[*TINY_PPO, *extra])


def _batches(tmp_path, monkeypatch, *extra: str) -> list:
    import navidiff.train.on_policy as on_policy

    monkeypatch.setenv("WANDB_MODE", "disabled")
    seen = []
    real_update = on_policy.update

    def spy(batch, *args, **kwargs):  # the batch GAE and the PPO loss read
        seen.append(batch.clone())
        return real_update(batch, *args, **kwargs)

    monkeypatch.setattr(on_policy, "update", spy)
    result = run_training(_cfg(f"run_dir={tmp_path / 'run'}", *extra))
    assert result["finished"] and len(seen) == 3
    return seen


def test_ppo_trains_on_the_true_social_reward_of_each_step(tmp_path, monkeypatch) -> None:
    """Every batch PPO updates on carries, per step, the env reward minus dt x the weighted preference terms
    (recomputed here from the stored pre-action state and the executed velocity); the env reward is kept."""
    cfg = _cfg()
    social = social_config(cfg)
    assert (social.w_dist, social.w_speed, social.w_side, social.dt) == (10.0, 1.0, 1.0, cfg.env.time_step)
    for batch in _batches(tmp_path, monkeypatch, "algo.train_reward=preference"):
        nxt = batch["next"]
        steps = batch.select(keys.ROBOT_STATE, keys.AGENTS, keys.AGENT_MASK, keys.AGENT_IS_STATIC, keys.PREFERENCE)
        steps.set(keys.ACTION, nxt[keys.ROBOT_STATE][..., 2:4])
        steps.set(keys.REWARD, nxt[keys.ENV_REWARD].reshape(batch.batch_size))
        want = social_reward(steps, social)
        torch.testing.assert_close(nxt[keys.REWARD].reshape(batch.batch_size), want)
        gap = nxt[keys.ENV_REWARD].reshape(batch.batch_size) - want  # what the preference terms cost
        assert (gap >= -1e-6).all() and (gap > 1e-3).any()  # 0.5-1.5 m asked of a tiny room: often short


def test_the_env_reward_stays_the_default(tmp_path, monkeypatch) -> None:
    for batch in _batches(tmp_path, monkeypatch):
        assert keys.ENV_REWARD not in batch["next"].keys()  # nothing relabelled, nothing copied


def test_true_return_weights_each_validation_term() -> None:
    social = social_config(_cfg())
    terms = {"env": 5.0, "dist": 0.4, "speed": 2.0, "speed_rel": 1.0, "side": 3.0}
    assert true_return(terms, social) == pytest.approx(5.0 - 0.25 * (10.0 * 0.4 + 1.0 * 2.0 + 1.0 * 3.0))


SIDE_ONLY = ["algo.train_reward_weights.w_dist=0", "algo.train_reward_weights.w_speed=0",
             "algo.train_reward_weights.w_side=4"]


def test_the_stage_weights_replace_the_teachers_for_the_ppo_stage_only(tmp_path, monkeypatch) -> None:
    """train_reward_weights {w_dist 0, w_speed 0, w_side 4}: PPO's reward is the env reward minus 4 dt per close
    human ahead on the wrong side, nothing else; the teachers' weights (social_config without stage) stay."""
    cfg = _cfg("algo.train_reward=preference", *SIDE_ONLY)
    assert (social_config(cfg).w_dist, social_config(cfg).w_side) == (10.0, 1.0)  # the teachers'
    stage = social_config(cfg, stage=True)
    assert (stage.w_dist, stage.w_speed, stage.w_side, stage.side_radius) == (0.0, 0.0, 4.0, 1.5)
    wrong = 0
    for batch in _batches(tmp_path, monkeypatch, "algo.train_reward=preference", *SIDE_ONLY):
        cost = (batch["next"][keys.ENV_REWARD] - batch["next"][keys.REWARD]) / (4.0 * cfg.env.time_step)
        torch.testing.assert_close(cost, cost.round())  # a whole number of wrong-side humans per step
        assert (cost >= 0).all()
        wrong += int(cost.sum())
    assert wrong > 0  # sides -1 / +1 in a tiny room: some steps have a human ahead on the wrong side


def test_a_pipelines_stage_weights_reach_its_ppo_stage_and_not_its_teachers() -> None:
    from navidiff.train.pipeline import pretrain_config

    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "experiment=navidiff", "run_dir=/nonexistent", "pretrain.train_reward=preference",
            "pretrain.train_reward_weights.w_side=4"])
    sub = pretrain_config(cfg)
    assert social_config(sub, stage=True).w_side == 4.0 and social_config(sub, stage=True).w_dist == 0.0  # experiment's
    assert social_config(cfg).w_side == 1.0  # the RLHF stage's teachers


def test_experiment_navidiff_pretrains_mirrored_on_the_side_term_alone() -> None:
    """The shipped pipeline (docs/training.md § The pre-training reward): side-mirrored actor, the PPO stage on the env
    reward plus 2 dt per close wrong-side human (no distance or speed term), the teachers at their own weights; the
    paper's pipeline is the swap back on the command line."""
    from navidiff.train.pipeline import pretrain_config

    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["experiment=navidiff", "run_dir=/nonexistent"])
        paper = compose(config_name="config", overrides=["experiment=navidiff", "run_dir=/nonexistent",
                                                          "pretrain.train_reward=env", "model.actor.side_mirror=false",
                                                          "pretrain.train_reward_weights=null"])
    sub = pretrain_config(cfg)
    assert cfg.model.actor.side_mirror is True and sub.algo.train_reward == "preference"
    stage = social_config(sub, stage=True)
    assert (stage.w_dist, stage.w_speed, stage.w_side) == (0.0, 0.0, 2.0)
    teachers = social_config(cfg)
    assert (teachers.w_dist, teachers.w_speed, teachers.w_side) == (10.0, 1.0, 1.0)
    assert pretrain_config(paper).algo.train_reward == "env" and paper.model.actor.side_mirror is False
    from navidiff.objectives.ppo import check_algo

    check_algo(pretrain_config(paper).algo)  # the paper's swap passes the start-up check


@pytest.mark.parametrize("extra, message", [
    (["algo.train_reward=oracle"], "algo.train_reward='oracle'"),
    (["algo=rlhf_ppo", "algo.train_reward=preference"], "must be env"),
    (["algo.train_reward_weights.w_side=4"], "train_reward_weights.w_side=4: only with algo.train_reward=preference"),
    (["algo.train_reward=preference", "algo.train_reward_weights.w_dist=-1"], "w_dist=-1: must be a number >= 0"),
    (["algo.train_reward=preference", "algo.train_reward_weights.side_radius=0"], "side_radius=0: must be a number > 0"),
    (["algo.train_reward=preference", "+algo.train_reward_weights.w_gap=1"], "w_gap=1: unknown weight"),
    (["algo.train_reward=preference", "algo.train_reward_weights.w_pass=-2"], "w_pass=-2: must be a number >= 0")])
def test_a_bad_train_reward_is_refused_at_start_up(tmp_path, extra, message) -> None:
    from navidiff.objectives.ppo import check_algo

    cfg = _cfg(*extra)
    with pytest.raises(ValueError, match=message.replace("'", ".")):
        check_algo(cfg.algo)


def _step_batch(side: float) -> "TensorDict":
    """One step (B = 1, T = 1): the robot (radius 0.3, v_pref 1) drives 0.25 m along +x; three humans: at
    (0.2, 0.5) (crosses abeam on its left: a pass on the right), at (0.2, -0.5) (a pass on the left), at
    (0.2, 2.0) (abeam outside the 1.5 m radius: no pass)."""
    from tensordict import TensorDict

    def state(x: float) -> tuple:
        robot = torch.tensor([[[x, 0.0, 1.0, 0.0, 0.3, 4.0, 0.0, 1.0, 0.0]]])
        agents = torch.tensor([[[[0.2, 0.5, 0.0, 0.0, 0.3], [0.2, -0.5, 0.0, 0.0, 0.3], [0.2, 2.0, 0.0, 0.0, 0.3]]]])
        return robot, agents

    (r0, a0), (r1, a1) = state(0.0), state(0.25)
    mask, static = torch.ones(1, 1, 3, dtype=torch.bool), torch.zeros(1, 1, 3, dtype=torch.bool)
    pref = torch.tensor([[[0.25, side, 1.0]]])
    return TensorDict({keys.ROBOT_STATE: r0, keys.AGENTS: a0, keys.AGENT_MASK: mask, keys.AGENT_IS_STATIC: static,
                       keys.PREFERENCE: pref, "next": {keys.ROBOT_STATE: r1, keys.AGENTS: a1, keys.AGENT_MASK: mask,
                                                       keys.AGENT_IS_STATIC: static}}, batch_size=[1, 1])


@pytest.mark.parametrize("side, wrong", [(1.0, 1), (-1.0, 1), (0.0, 0)])
def test_wrong_passes_count_the_metrics_passes_on_the_other_side(side, wrong) -> None:
    """Hand case: one human passed on each side and one beyond the radius; whichever side is asked, the other
    pass is wrong (1); no side asked, none; with only the human on the left, wrong only when the left is asked
    (passing_side -1), which pins the sign convention."""
    from navidiff.train.true_reward import wrong_passes

    assert wrong_passes(_step_batch(side), radius=1.5).tolist() == [[wrong]]
    batch = _step_batch(side)
    batch["next", keys.ROBOT_STATE][..., 2:4] = 0.0  # standing still: no pass (the metric's moving steps)
    assert wrong_passes(batch, radius=1.5).tolist() == [[0]]
    assert wrong_passes(_step_batch(side), radius=0.5).tolist() == [[0]]  # |(-0.05, 0.5)| > 0.5: outside
    batch = _step_batch(side)
    for k in (keys.AGENT_MASK, ("next", keys.AGENT_MASK)):  # only the human passed on the robot's left remains
        batch[k][..., 1] = False
    assert wrong_passes(batch, radius=1.5).tolist() == [[{1.0: 0, -1.0: 1, 0.0: 0}[side]]]  # the side's sign


def test_w_pass_charges_each_wrong_side_pass_of_the_ppo_stage(tmp_path, monkeypatch) -> None:
    """train_reward_weights.w_pass 3 (the other terms 0): every PPO batch's reward is the env reward minus 3 per
    wrong-side pass of its steps (wrong_passes, recomputed here), some > 0; the teachers' weights do not change."""
    from navidiff.train.true_reward import wrong_passes

    extra = ["algo.train_reward=preference", "algo.train_reward_weights.w_dist=0", "algo.train_reward_weights.w_speed=0",
             "algo.train_reward_weights.w_side=0", "algo.train_reward_weights.w_pass=3",
             "env.num_humans=6", "algo.rollout_steps=30", "algo.total_frames=360"]  # enough passes to count some
    assert social_config(_cfg(*extra), stage=True).w_side == 0.0
    total = 0
    for batch in _batches(tmp_path, monkeypatch, *extra):
        nxt = batch["next"]
        n = wrong_passes(batch, 1.5).to(nxt[keys.REWARD].dtype).reshape(nxt[keys.REWARD].shape)
        torch.testing.assert_close(nxt[keys.ENV_REWARD] - nxt[keys.REWARD], 3.0 * n)
        total += int(n.sum())
    assert total > 0  # sides -1 / +1 among six humans in a tiny room: some passes on the wrong side
