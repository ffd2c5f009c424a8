"""algo.best_by=trained: validation ranks fine-tuned candidates by the return of the reward the stage trains on.

The discounted preference sums of a validation rollout are hand-computed on a constructed record; each reward's
trained return is checked against its formula; a reward model refitted after the best candidate was validated
must score that candidate again (a stale score would keep the pre-trained policy forever).
"""
from __future__ import annotations

import math

import pytest
import torch
from omegaconf import OmegaConf

import navidiff.train.loop as loop
from navidiff.train.loop import BEST_STATE, validate_and_keep_best, validation_terms
from navidiff.train.rlhf import PreferenceFeedback, check_rlhf

from test_rlhf_pipeline import _cfg

pytestmark = pytest.mark.usefixtures("one_thread")


def _record() -> dict:
    """Two episodes of 3 steps (dt 0.5 s, v_pref 2 m/s: the discount of step t is 0.9 ** t at gamma 0.9); the
    second dies after its first step. The robot (radius 0.3) moves +0.5 m along x per step (1 m/s); one human
    (radius 0.3) stands at (0.5, 1.0); preference: 0.45 m, side -1 (pass on the left), speed fraction 0.6."""
    b, t = 2, 3
    xs = torch.tensor([0.0, 0.5, 1.0, 1.5], dtype=torch.float64)
    robot = torch.stack((xs, torch.zeros(4, dtype=torch.float64)), -1).expand(b, t + 1, 2).clone()
    return {
        "alive": torch.tensor([[True, True, True], [True, False, False]]),
        "robot": robot,
        "robot_vel": torch.tensor([1.0, 0.0], dtype=torch.float64).expand(b, t, 2).clone(),
        "agents": torch.tensor([0.5, 1.0], dtype=torch.float64).expand(b, t + 1, 1, 2).clone(),
        "agent_radius": torch.full((b, 1), 0.3, dtype=torch.float64),
        "robot_radius": torch.full((b,), 0.3, dtype=torch.float64),
        "v_pref": torch.full((b,), 2.0, dtype=torch.float64),
        "agent_mask_t": torch.ones(b, t + 1, 1, dtype=torch.bool),
        "agent_is_static": torch.zeros(b, 1, dtype=torch.bool),
        "preference": torch.tensor([0.45, -1.0, 0.6], dtype=torch.float64).expand(b, 3).clone(),
        "dt": 0.5,
    }


def test_validation_terms_by_hand() -> None:
    """Pre-step gaps 0.518, 0.400, 0.518 m: 0.05 m short at step 1 only; speed |1.0 - 0.6 * 2| = 0.2 m/s (0.1 of
    v_pref) every step; the human is ahead, within 1.5 m and on the robot's left (wrong for side -1) at step 0
    only (abeam at step 1)."""
    values = {"discounted_return": torch.tensor([3.0, -1.0], dtype=torch.float64)}
    terms = validation_terms(_record(), values, gamma=0.9)
    disc = 1.0 + 0.9 + 0.81
    want = {"env": 1.0, "dist": (0.9 * 0.05 + 0.0) / 2, "speed": (0.2 * disc + 0.2) / 2,
            "speed_rel": (0.1 * disc + 0.1) / 2, "side": 1.0}
    assert terms.keys() == want.keys()
    for k, v in want.items():
        assert terms[k] == pytest.approx(v, abs=1e-9), k
    no_pref = {k: v for k, v in _record().items() if k != "preference"}
    assert validation_terms(no_pref, values, gamma=0.9) == {"env": 1.0}


TERMS = {"env": 3.0, "dist": 0.5, "speed": 1.0, "speed_rel": 0.25, "side": 2.0}


def test_trained_return_of_each_reward(tmp_path) -> None:
    """env: the env return; oracle: minus dt * (10 dist + 1 speed + 1 side) (navidiff-pref-v1); residual
    linear: plus the ensemble mean of the members' weights on (dist, speed / v_pref, side), 0 before a fit."""
    def feedback(*extra: str) -> PreferenceFeedback:
        return PreferenceFeedback(_cfg(f"run_dir={tmp_path}", "algo.best_by=trained", *extra))

    assert feedback("algo.learned_reward=env").trained_return(TERMS) == 3.0
    oracle = feedback("algo.learned_reward=oracle")
    dt = oracle.social.dt
    assert oracle.trained_return(TERMS) == pytest.approx(3.0 - dt * (10 * 0.5 + 1.0 + 2.0))
    residual = feedback()  # experiment=navidiff: residual, compliance, linear
    assert residual.trained_return(TERMS) == 3.0  # zero-started
    assert residual.linear_weights().tolist() == [0.0, 0.0, 0.0] and oracle.linear_weights() is None
    with torch.no_grad():
        for member, w in zip(residual.model.ensemble.members, ([-1.0, -2.0, -3.0], [-3.0, -2.0, -1.0], [-2.0, -5.0, -2.0])):
            member[0].weight.copy_(torch.tensor([w]))
    assert residual.trained_return(TERMS) == pytest.approx(3.0 - 2.0 * 0.5 - 3.0 * 0.25 - 2.0 * 2.0)
    assert residual.linear_weights().tolist() == pytest.approx([-2.0, -3.0, -2.0])  # the members' mean, logged per round
    for store in (oracle.store, residual.store):
        store.close()


def test_best_by_trained_needs_a_reward_validation_can_score() -> None:
    for ok in (["algo.learned_reward=env"], ["algo.learned_reward=oracle"], []):
        check_rlhf(_cfg("algo.best_by=trained", *ok).algo)
    with pytest.raises(ValueError, match=r"algo.best_by='trained' with algo.learned_reward='residual' and "
                                         r"algo.reward_net='mlp'.*allowed otherwise: best_by return \| success"):
        check_rlhf(_cfg("algo.best_by=trained", "algo.reward_net=mlp").algo)


class _Actor:
    def eval(self) -> None: ...
    def train(self) -> None: ...


@pytest.mark.parametrize("best_by,best", [("trained", 10), ("return", 0)])
def test_a_refitted_reward_scores_the_best_candidate_again(monkeypatch, best_by, best) -> None:
    """The pre-trained policy (iteration 0) validates with env return 2.0 and a large speed sum, the candidate
    of iteration 10 with 1.9 and a small one; the reward model is fitted in between (weight -1 on speed / v_pref).
    Scored now, the pre-trained policy's trained return is 2 - 4 = -2 and the candidate's 0.9: the candidate wins
    under best_by=trained, while best_by=return keeps the pre-trained policy (1.9 < 2.0)."""
    runs = iter([{**TERMS, "env": 2.0, "speed_rel": 4.0}, {**TERMS, "env": 1.9, "speed_rel": 1.0}])

    def fake_validate(policy, cfg, episodes, humans=None):
        terms = next(runs)
        return {"success_rate": 0.9, "discounted_return": terms["env"], "terms": terms}

    monkeypatch.setattr(loop, "validate", fake_validate)
    weight = {"speed_rel": 0.0}

    def trained_return(terms: dict) -> float:
        return terms["env"] + weight["speed_rel"] * terms["speed_rel"]

    cfg = OmegaConf.create({"algo": {"best_by": best_by, "best_success_tolerance": 0.01, "val_episodes": 5},
                            "train": {"eval_episodes": 5}})
    state, saved = {"iteration": 0, **BEST_STATE}, []
    for it in (0, 10):
        state["iteration"] = it
        row: dict = {}
        val = validate_and_keep_best(_Actor(), None, cfg, state, row, lambda name: saved.append(it), trained_return)
        assert row["val_trained_return"] == val["trained_return"]
        weight["speed_rel"] = -1.0  # the round between the two validations
    assert saved == sorted({0, best}) and state["best_iteration"] == best
    assert math.isclose(val["trained_return"], 1.9 - 1.0)
    if best_by == "trained":
        assert state["best_return"] == pytest.approx(0.9) and state["best_terms"]["speed_rel"] == 1.0
