"""recipes/navigate.py: a language command -> goal and preference -> episodes, metrics, figures; warnings and errors."""
from __future__ import annotations

import json
import subprocess
import sys

import torch
from omegaconf import OmegaConf

from conftest import REPO_ROOT
from navidiff.deploy.policy import deploy_policy_of
from navidiff.envs import make_env_config
from navidiff.train.loop import make_models, make_train_env

TINY = ["env=tiny", "env.num_humans=2", "navigate.episodes=6", "eval.bootstrap=20", "navigate.gif=false"]
TRAINED = ["env.preference.social_distance_range=[0.2,0.6]", "env.preference.sides=[-1,0,1]",
           "env.preference.speed_fraction_range=[0.5,1.0]", "algo.num_envs=1", "model.encoder.d_model=16",
           "model.encoder.heads=2", "model.encoder.ffn=32"]
ENV = {"WANDB_MODE": "disabled", "PATH": "/usr/bin:/bin"}


def _navigate(tmp_path, name, *args):
    return subprocess.run([sys.executable, "recipes/navigate.py", *TINY, *args, f"hydra.run.dir={tmp_path / name}"],
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, env=ENV)


def test_orca_goes_to_the_named_place_with_the_commands_preference(tmp_path) -> None:
    out = _navigate(tmp_path, "orca", "policy=orca", "navigate.gif=true",
                    "command=go to the kitchen and keep at least one metre from people")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "does not read the preference" in out.stderr  # ORCA ignores I_C: only the goal changes
    report = json.loads((tmp_path / "orca" / "navigate.json").read_text())
    assert report["goal"] == [-6.0, 4.0] and report["command"]["place"] == "kitchen"
    assert report["preference"] == [1.0, 0.0, 1.0] and report["reads_preference"] is False
    s = report["summary"]
    assert s["episodes"] == 6 and {"distance_compliance", "speed_ratio", "min_human_gap"} <= set(s)
    saved = OmegaConf.load(tmp_path / "orca" / "config.yaml")
    assert list(saved.env.robot.goal) == [-6.0, 4.0] and list(saved.env.preference.social_distance_range) == [1.0, 1.0]
    for f in ("navigate_ep0.png", "navigate_ep0.gif"):
        assert (tmp_path / "orca" / f).stat().st_size > 1000, f
    assert "success:" in out.stdout and "report:" in out.stdout


def test_checkpoint_reading_the_preference_and_the_trained_range(tmp_path) -> None:
    cfg = make_env_config(["env=tiny", "env.num_humans=2", *TRAINED, "model/ph=port_hamiltonian"])
    torch.manual_seed(0)
    actor, _ = make_models(cfg, make_train_env(cfg))
    policy = deploy_policy_of(actor, cfg)
    torch.save({"policy": policy, "config": OmegaConf.to_container(cfg, resolve=True)}, tmp_path / "policy.pt")
    common = [f"checkpoint={tmp_path / 'policy.pt'}", *TRAINED]
    ok = _navigate(tmp_path, "inside", *common, "eval.speed_cap=deploy",  # the saved policy is uncapped
                   "command='go to the door, keep 40 cm from people, pass on the left'")
    assert ok.returncode == 0, ok.stderr[-3000:]
    assert "does not read" not in ok.stderr and "outside what the policy was trained on" not in ok.stderr
    report = json.loads((tmp_path / "inside" / "navigate.json").read_text())
    assert report["reads_preference"] is True and report["preference"][:2] == [0.4, -1.0]
    assert report["policy"] == "policy_capped"
    far = _navigate(tmp_path, "outside", *common, "command=give people plenty of space")
    assert far.returncode == 0, far.stderr[-3000:]
    assert "outside what the policy was trained on: social_distance 1.5 m (trained on 0.2-0.6 m)" in far.stderr
    assert json.loads((tmp_path / "outside" / "navigate.json").read_text())["goal"] is None  # the scenario's goal


def test_a_command_it_cannot_parse_or_none_stops_it(tmp_path) -> None:
    bad = _navigate(tmp_path, "moon", "policy=orca", "command=go to the moon")
    assert bad.returncode != 0 and "unknown place 'moon'" in bad.stderr
    empty = _navigate(tmp_path, "empty", "policy=orca")
    assert empty.returncode != 0 and "command is empty" in empty.stderr
    assert not (tmp_path / "moon" / "navigate.json").exists()
