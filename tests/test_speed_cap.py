"""`speed_cap`: a learned robot's command capped at the preference's speed, in training and deployed."""
from __future__ import annotations

import pytest
import torch

from navidiff import keys
from navidiff.deploy import deploy_policy_of
from navidiff.envs.factory import make_env, make_env_config
from navidiff.envs.speed_cap import cap_speed
from navidiff.eval.rollout import rollout_events
from navidiff.train.loop import load_resumable, make_train_env
from test_train import _constant

pytestmark = pytest.mark.usefixtures("one_thread")

EMPTY = ["env=tiny", "env.num_humans=0", "env.num_static=0", "algo.num_envs=3", "seed=5",
         "env.preference.speed_fraction_range=[0.5,0.5]"]


def test_cap_by_hand() -> None:
    robot = torch.zeros(4, 9)
    robot[:, 7] = torch.tensor([1.0, 1.0, 2.0, 1.0])  # v_pref
    pref = torch.tensor([[0.25, 0, 0.5], [0.25, 0, 0.5], [0.25, 0, 0.6], [0.25, 0, 1.0]])
    action = torch.tensor([[0.6, 0.8], [0.1, -0.2], [0.0, 0.0], [1.2, -1.6]])
    got = cap_speed(action, robot, pref)
    want = torch.tensor([[0.3, 0.4], [0.1, -0.2], [0.0, 0.0], [0.6, -0.8]])  # |a| 1 -> 0.5; under; zero; 2 -> 1
    torch.testing.assert_close(got, want)
    uni = cap_speed(torch.tensor([[0.9, 0.3], [0.2, -1.0], [0.5, 0.5], [0.7, 2.0]]), robot, pref, unicycle=True)
    torch.testing.assert_close(uni, torch.tensor([[0.5, 0.3], [0.2, -1.0], [0.5, 0.5], [0.7, 2.0]]))


@pytest.mark.parametrize("mode", ["train", "deploy", "none"])
def test_training_env_executes_the_capped_command_only_under_train_and_keeps_the_sample(mode: str) -> None:
    cfg = make_env_config([*EMPTY, f"speed_cap={mode}"])
    env = make_train_env(cfg)
    td = env.rollout(3, _constant([1.0, 0.0]), break_when_any_done=False)
    assert torch.equal(td[keys.ACTION], torch.ones(3, 3, 1) * torch.tensor([1.0, 0.0]))  # the collected sample
    speed = td["next", keys.ROBOT_STATE][..., 2:4].norm(dim=-1)
    torch.testing.assert_close(speed, torch.full((3, 3), 0.5 if mode == "train" else 1.0))


@pytest.mark.parametrize("mode", ["deploy", "train"])
def test_deployed_policy_caps_and_is_unchanged_at_full_speed(mode: str) -> None:
    cfg = make_env_config([*EMPTY, f"speed_cap={mode}"])
    bare = make_env(cfg, batch_size=3, seed=5, transforms=False)
    capped = deploy_policy_of(_constant([1.0, 0.0]), cfg)
    assert capped.speed_cap and capped.action_frame == "robot"
    record = rollout_events(bare, capped)
    speed = record["robot_vel"].norm(dim=-1)[record["alive"].bool()]
    torch.testing.assert_close(speed, torch.full_like(speed, 0.5))
    full = make_env_config([*EMPTY[:-1], f"speed_cap={mode}"])  # speed fraction 1: the cap is the v_pref clip
    plain = deploy_policy_of(_constant([1.0, 0.0]), make_env_config(EMPTY[:-1]))
    assert not plain.speed_cap
    a = rollout_events(make_env(full, batch_size=3, seed=5, transforms=False), deploy_policy_of(_constant([1.0, 0.0]), full))
    b = rollout_events(make_env(full, batch_size=3, seed=5, transforms=False), plain)
    assert torch.equal(a["robot_vel"], b["robot_vel"]) and torch.equal(a["robot"], b["robot"])


def test_bad_value_names_the_field() -> None:
    cfg = make_env_config(EMPTY)
    for bad in ("yes", True):
        cfg.speed_cap = bad
        with pytest.raises(ValueError, match=rf"speed_cap={bad!r}: allowed: none, deploy, train"):
            make_train_env(cfg)
        with pytest.raises(ValueError, match=rf"speed_cap={bad!r}"):
            deploy_policy_of(_constant([1.0, 0.0]), cfg)
    cfg.speed_cap = False  # YAML false, as null: no cap
    assert not deploy_policy_of(_constant([1.0, 0.0]), cfg).speed_cap


def test_checkpoint_before_the_field_resumes_with_it_off_and_a_changed_cap_is_refused(tmp_path) -> None:
    from omegaconf import OmegaConf

    from navidiff.train.checkpoint import CHECKPOINT_KEYS, atomic_save

    new = OmegaConf.to_container(make_env_config(EMPTY), resolve=True)
    old = {k: v for k, v in new.items() if k != "speed_cap"}  # written before the field existed
    atomic_save({**{k: 0 for k in CHECKPOINT_KEYS}, "config": old}, tmp_path / "old.pt")
    with pytest.warns(UserWarning, match="added since this checkpoint was written resume at their current values: "
                                         "speed_cap='none'"):
        load_resumable(tmp_path / "old.pt", new)
    atomic_save({**{k: 0 for k in CHECKPOINT_KEYS}, "config": new}, tmp_path / "capped.pt")
    with pytest.raises(ValueError, match=r"\(speed_cap differ\)"):
        load_resumable(tmp_path / "capped.pt", {**new, "speed_cap": "train"})


def test_eval_speed_cap_rebuilds_a_saved_policy_with_or_without_the_cap() -> None:
    """eval.speed_cap: an uncapped DeployPolicy tested as `deploy` runs at the asked 0.5 m/s (reported as
    <name>_capped), a capped one tested as `none` at the full 1 m/s (<name>_uncapped); null or the saved mode keeps
    the very object; anything but a DeployPolicy, or an unknown mode, is refused naming the field."""
    from navidiff.eval.config_check import check_eval_config
    from navidiff.eval.evaluate import recap

    cfg = make_env_config(EMPTY)
    plain = deploy_policy_of(_constant([1.0, 0.0]), cfg)
    capped, name = recap(plain, "deploy", "run", "p.pt")
    assert capped.speed_cap and name == "run_capped" and capped.module[1] is plain.module[1]
    uncapped, back = recap(capped, "none", "run", "p.pt")
    assert not uncapped.speed_cap and back == "run_uncapped"
    for policy, want in ((capped, 0.5), (uncapped, 1.0)):
        record = rollout_events(make_env(cfg, batch_size=3, seed=5, transforms=False), policy)
        speed = record["robot_vel"].norm(dim=-1)[record["alive"].bool()]
        torch.testing.assert_close(speed, torch.full_like(speed, want))
    assert recap(plain, None, "run", "p.pt") == (plain, "run") and recap(plain, "none", "run", "p.pt") == (plain, "run")
    with pytest.raises(ValueError, match=r"eval.speed_cap='deploy': checkpoint='p.pt' holds a TensorDictModule, not"):
        recap(_constant([1.0, 0.0]), "deploy", "run", "p.pt")
    cfg.eval.speed_cap = "train"
    with pytest.raises(ValueError, match=r"eval.speed_cap='train': allowed: null \(as saved\), none, deploy"):
        check_eval_config(cfg, settings=False)
