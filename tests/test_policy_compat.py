"""Policies saved by an older revision still load and act as they did (tests/data/policies, written by
tests/data/make_policy_fixtures.py). A run's policy.pt pickles its modules, so an attribute that a later revision
adds to one of their classes (read in forward) breaks every policy.pt saved before it unless the class gives it a
default: found once, with `ConditionEncoder.normalize` (2026-12-21). A change that alters what an old policy
commands fails here too; if that change is intended, say so and add fixtures of the new revision beside these."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from navidiff.eval.evaluate import load_policy_and_config

from conftest import REPO_ROOT

pytestmark = pytest.mark.usefixtures("one_thread")

FIXTURES = sorted((REPO_ROOT / "tests" / "data" / "policies").glob("*.pt"))


def _rollout(policy, cfg) -> torch.Tensor:
    import importlib.util

    spec = importlib.util.spec_from_file_location("fixtures", REPO_ROOT / "tests" / "data" / "make_policy_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.rollout_actions(policy, cfg)


def test_there_are_fixtures_of_both_actor_families() -> None:
    names = {p.name.split("_")[0] for p in FIXTURES}
    assert {"navidiff", "navistar"} <= names


@pytest.mark.parametrize("path", FIXTURES, ids=[p.stem for p in FIXTURES])
def test_an_old_policy_loads_and_commands_what_it_did(path: Path) -> None:
    policy, config = load_policy_and_config(path)
    recorded = torch.load(path, weights_only=False)["actions"]
    cfg = OmegaConf.create(config)
    got = _rollout(policy, cfg)
    assert got.shape == recorded.shape and recorded.abs().sum() > 0  # the robot moved
    torch.testing.assert_close(got, recorded, rtol=1e-5, atol=1e-6)
