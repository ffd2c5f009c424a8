"""algo=rlhf_ppo: the feedback stage on PPO (env=tiny): rounds, relabelled batches before GAE, kill-and-resume."""
from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir

from navidiff import keys
from navidiff.train.checkpoint import load_checkpoint
from navidiff.train.logging import CSVWriter
from navidiff.train.pipeline import run_training

from conftest import REPO_ROOT
from test_rlhf_pipeline import TINY, _expected_reward

pytestmark = pytest.mark.usefixtures("one_thread")

SAC_ONLY = ("algo.frames_per_batch", "algo.batch_size", "algo.updates_per_batch", "algo.q_warmup_updates",
            "algo.q_hidden")  # TINY's SAC fields, which algo=rlhf_ppo does not have
PPO = ["algo.num_envs=4", "algo.rollout_steps=10", "algo.total_frames=800"]  # 20 iterations of 40


def _cfg(*extra: str):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config",
                       overrides=[*(o for o in TINY if not o.startswith(SAC_ONLY) and o != "algo=rlhf"), *PPO, *extra])


def test_rlhf_ppo_pipeline_asks_learns_relabels_and_resumes(tmp_path, monkeypatch) -> None:
    """PPO stage, then PPO on the learned reward: three rounds of 20 labels at 200 / 400 / 600 frames, each
    batch relabelled by the model of the moment before its update (the batch's reward is the env reward plus
    the model), the pre-trained policy validated first; killed after 8 iterations, the same command finishes
    without asking a round twice."""
    import navidiff.train.on_policy as on_policy

    monkeypatch.setenv("WANDB_MODE", "disabled")
    seen = []
    real_update = on_policy.update

    def spy(batch, *args, **kwargs):  # the batch PPO's GAE and loss read
        seen.append(batch.clone())
        return real_update(batch, *args, **kwargs)

    monkeypatch.setattr(on_policy, "update", spy)
    run = tmp_path / "run"
    first = run_training(_cfg(f"run_dir={run}", "train.max_iterations=8"))
    assert not first["finished"] and first["iteration"] == 8 and first["best_iteration"] >= 0
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt["feedback"]["rounds"] == 1 and ckpt["feedback"]["trained"]
    result = run_training(_cfg(f"run_dir={run}", "train.max_iterations=null"))
    assert result["finished"] and result["frames"] == 800 and result["resumed_from"] == 8
    rows = CSVWriter(run / "train.csv").rows()
    assert [int(r["iteration"]) for r in rows] == list(range(1, 21))
    labelled = [(int(r["iteration"]), int(float(r["rlhf_labels"]))) for r in rows if r.get("rlhf_labels")]
    assert labelled == [(5, 20), (10, 40), (15, 60)]  # the round is due once frames reach 200, 400, 600
    assert all(r.get("val_trained_return") for r in rows if r.get("val_success_rate"))
    assert len(seen) == 2 + 20  # the PPO stage's 2 batches, then one per fine-tuning iteration
    for b in seen[2:6]:  # fine-tuning iterations 1-4, before the first round: the env reward
        assert torch.equal(b["next", keys.REWARD], b["next", keys.ENV_REWARD])
    round_batch = seen[2 + 4]  # iteration 5: its round fits the first model, which relabels this batch before PPO
    assert not torch.allclose(round_batch["next", keys.REWARD], round_batch["next", keys.ENV_REWARD])
    # the last batch carries the env reward plus the last round's model (rounds stop at max_feedback)
    final = load_checkpoint(run / "checkpoint.pt")["feedback"]["model"]
    from navidiff.train.rlhf import PreferenceFeedback

    fb = PreferenceFeedback(_cfg(f"run_dir={tmp_path / 'probe'}"))
    fb.model.load_state_dict(final)
    last = seen[-1]
    want = _expected_reward(fb, last)
    assert torch.allclose(last["next", keys.REWARD].squeeze(-1), want, atol=1e-5)
    assert not torch.allclose(last["next", keys.REWARD], last["next", keys.ENV_REWARD])  # the model is not zero
    fb.store.close()


def test_rlhf_ppo_needs_ppo_fields_and_a_scorable_reward() -> None:
    from navidiff.objectives.ppo import check_algo
    from navidiff.train.rlhf import check_rlhf

    cfg = _cfg()
    check_algo(cfg.algo)
    check_rlhf(cfg.algo)
    assert cfg.algo.best_by == "trained" and cfg.algo.test_policy == "best"
    with pytest.raises(ValueError, match=r"algo.best_by='trained' with algo.learned_reward='all'"):
        check_rlhf(_cfg("algo.learned_reward=all").algo)


def test_critic_only_update_moves_the_critic_alone(tmp_path) -> None:
    """algo.critic_warmup_frames: a critic-only PPO step (experiment=navidiff: the critic's value MLP reads the
    actor's encoder) changes no actor parameter, the shared encoder included, and does change the value head;
    a normal step changes the actor."""
    from navidiff.models.factory import make_eps_aux_loss
    from navidiff.train.loop import make_models, make_train_env
    from navidiff.train.on_policy import make_collector, make_loss, make_optimizer, update

    cfg = _cfg(f"run_dir={tmp_path}")
    assert cfg.model.critic.share_encoder
    torch.manual_seed(0)
    env = make_train_env(cfg)
    actor, critic = make_models(cfg, env)
    loss, gae = make_loss(cfg, actor, critic)
    optim = make_optimizer(cfg.algo, loss)
    collector = make_collector(env, actor, cfg.algo, 40)
    batch = next(iter(collector))
    collector.shutdown()
    actor_ids = {id(p) for p in actor.parameters()}
    head = [p for p in critic.parameters() if id(p) not in actor_ids]
    before_actor = [p.detach().clone() for p in actor.parameters()]
    before_head = [p.detach().clone() for p in head]
    stats = update(batch.clone(), loss, gae, optim, cfg.algo, torch.Generator().manual_seed(0),
                   make_eps_aux_loss(actor), frozen=actor.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before_actor, actor.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(before_head, head)) and stats["loss"] == pytest.approx(stats["loss_critic"])
    update(batch.clone(), loss, gae, optim, cfg.algo, torch.Generator().manual_seed(0), make_eps_aux_loss(actor))
    assert any(not torch.equal(a, b) for a, b in zip(before_actor, actor.parameters()))
    env.close()


def test_init_optimizer_carries_adams_moments_with_this_stages_lr(tmp_path, monkeypatch) -> None:
    """algo.init_optimizer=true: the fine-tuning stage's Adam continues the PPO stage's (each parameter's step
    count goes on from the source checkpoint's, here 2 PPO-stage iterations x 5 epochs x 2 minibatches = 20, by 10 per
    iteration) at this stage's lr; a fresh one would count from 0. An optimizer that does not fit, and a value
    that is not a bool, are refused naming the field."""
    from navidiff.objectives.ppo import check_algo
    from navidiff.train.on_policy import warm_start_optimizer

    monkeypatch.setenv("WANDB_MODE", "disabled")
    run = tmp_path / "run"
    run_training(_cfg(f"run_dir={run}", "algo.init_optimizer=true", "algo.lr=2e-4", "train.max_iterations=2"))
    pre = load_checkpoint(run / "pretrain" / "checkpoint.pt")["optimizer"]
    fine = load_checkpoint(run / "checkpoint.pt")["optimizer"]
    steps = lambda opt: {int(s["step"]) for s in opt["state"].values()}  # noqa: E731
    assert steps(pre) == {20} and steps(fine) == {40}  # 2 fine-tuning iterations (train.max_iterations=2)
    for k in fine["state"]:
        assert not torch.equal(fine["state"][k]["exp_avg_sq"], torch.zeros_like(fine["state"][k]["exp_avg_sq"]))
    assert [g["lr"] for g in fine["param_groups"]] == [pytest.approx(2e-4 * (1 - 40 / 800))]  # iteration 2 of 20, annealed
    small = torch.optim.Adam([torch.nn.Parameter(torch.zeros(3))], lr=1e-3)
    with pytest.raises(ValueError, match=r"algo.init_optimizer=true: the optimizer of algo.init_from='src.pt'"):
        warm_start_optimizer(small, {"optimizer": pre}, "src.pt", _cfg().algo)
    with pytest.raises(ValueError, match=r"algo.init_optimizer='yes'"):
        check_algo(_cfg("algo.init_optimizer=yes").algo)
